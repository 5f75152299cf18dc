"""Faults and bad input at topic level: kills and restarts, and fuzzing on every topic
(parameter fuzzing and isolation between graphs: test_fault_isolation.py).

Each test bounds its time, runs its own graph on its own ROS domain and ends every process
it started (the make_session fixture). Figures (messages sent, cases tried) are printed
as ``FIGURE name=value`` lines for the README's reliability table (``pytest -s``).
"""
import math
import signal
import time

import numpy as np
import pytest
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_msgs.msg import Float64MultiArray

from graph_helpers import alone
from graph_helpers import clean_starts
from graph_helpers import figure
from graph_helpers import integral_of_a_fresh_pid
from graph_helpers import joint_state_arrays
from graph_helpers import logs_of
from graph_helpers import node_lines
from graph_helpers import offline
from graph_helpers import wait_for_log
from graph_helpers import wait_for_more
from twolink_core import interfaces
from twolink_core.wire.cdr import header_stamp_ns
from twolink_ros.messages import JOINT_STATE_CODEC

pytestmark = pytest.mark.ros
TERMS = interfaces.CONTROLLER_TERM_NAMES


def terms_of(msg):
    """A controller/terms message as {term: (joint1, joint2)}."""
    data = list(msg.data)
    return {name: (data[2 * i], data[2 * i + 1]) for i, name in enumerate(TERMS)}


# -- kills and restarts ----------------------------------------------------------------

@pytest.mark.wallclock                      # a 0.3 s lockstep watchdog
def test_controller_killed_then_restarted_resumes_bumpless(make_session, tmp_path):
    """kill -9 of the controller: 0 V within the watchdog timeout, the plant and the
    recorder run on; a new controller takes over without a bump - its integral starts at
    zero (no stale wind-up) and its derivative acts on the measured velocity (no kick).
    A watchdog trip after the restart (a stall on a loaded machine) is allowed: the
    bumpless start is checked on the first sample itself."""
    kd = 0.05                                 # a derivative a kick would show (V s/rad)
    session = make_session(record_to=str(tmp_path / 'bag'),
                           arrangement=alone(interfaces.CONTROLLER_NODE),
                           overrides=['timing.lockstep_timeout_s:=0.3',
                                      f'controller.joint1.d:={kd}',
                                      f'controller.joint2.d:={kd}'])
    states = session.record(interfaces.JOINT_STATES, JointState)
    volts = session.record(interfaces.VOLTAGE[0], Float64)
    terms = session.record(interfaces.CONTROLLER_TERMS, Float64MultiArray)
    session.start()
    session.run_until_sim_time(1.5, timeout_s=120)
    before = terms_of(terms.messages[-1])
    assert abs(before['i'][0]) > 0.3, 'the integral should be holding the arm by now'
    n_terms = len(terms)
    session.graph.kill(interfaces.CONTROLLER_NODE, signal.SIGKILL)
    mark = len(volts)
    sim_at_kill = session.now_ns(interfaces.JOINT_STATES)
    # the bridge's watchdog answers every step with 0 V once it trips: the plant runs on
    # (the commands still in flight at the kill come before the first 0 V)
    session.spin_until(lambda: len(volts) > mark and volts.messages[-1].data == 0.0, 60,
                       'a 0 V after the kill', allow_dead=True)
    first_zero = len(volts) - 1
    wait_for_more(session, volts, 100, 60, allow_dead=True)
    settled = [m.data for m in volts.messages[first_zero:]]
    assert all(v == 0.0 for v in settled), 'a command after the watchdog\'s 0 V'
    session.run_until_sim_time(sim_at_kill / 1e9 + 0.2, 60, allow_dead=True)
    sim_outage = session.now_ns(interfaces.JOINT_STATES)
    assert sim_outage > sim_at_kill + 100_000_000, 'the plant stopped with the controller'
    n_terms = len(terms)
    session.restart(interfaces.CONTROLLER_NODE)
    session.spin_until(lambda: len(terms) > n_terms + 500, 120, 'control to resume')
    session.run_until_sim_time(session.now_ns(interfaces.JOINT_STATES) / 1e9 + 1.0, 120)
    session.close()
    # The probe matches the new controller's publisher some time after it starts, so it
    # may not see the first samples: the controller logs its first one, terms included.
    # It must be exactly what a PID with a clean state computes from that sample's error
    # and measured rate (a stale integral would differ), with the derivative acting on
    # the measured velocity (an error-difference derivative would kick).
    stamp, first = clean_starts(logs_of(session, interfaces.CONTROLLER_NODE))[-1]
    assert stamp > sim_at_kill
    from twolink_core.control.pid import Pid
    from twolink_core.control.pid import PidGains
    for j in (0, 1):
        rate = first['d'][j] / kd                          # = qd_ref - qd_measured
        assert abs(rate) < 20.0, f'derivative kick: {first["d"][j]:.3g} V'
        assert integral_of_a_fresh_pid(first, j, kd) == pytest.approx(first['i'][j],
                                                                      abs=1e-12), (j, first)
        offset = first['friction'][j] + first['feedforward'][j]
        stale = Pid(PidGains(d=kd))
        stale.i_term = before['i'][j]
        stale.update(first['error'][j], 1e-3, error_dot=rate, offset=offset)
        assert abs(stale.last.i - first['i'][j]) > 0.1 or abs(before['i'][j]) < 0.1
    assert len(terms) > n_terms + 400                      # control resumed
    final = terms_of(terms.messages[-1])
    assert abs(final['error'][0]) < abs(first['error'][0]) or abs(first['error'][0]) < 0.01
    # the recorder recorded through the outage: every plant step, none missing
    from twolink_analysis.bagread import read_bag
    bag = read_bag(str(tmp_path / 'bag'))
    stamps = bag.find(interfaces.JOINT_STATES).stamp
    assert np.array_equal(stamps, np.arange(len(stamps)) * 1_000_000)
    assert len(stamps) >= len(states) - 5
    figure('controller_kill_outage_sim_s', round((sim_outage - sim_at_kill) / 1e9, 2))


def test_plant_killed_then_restarted_the_others_warn_and_resume(make_session):
    """kill -9 of the plant: bridge, controller and trajectory warn that their inputs
    stopped and stay up; a new plant starts at t = 0, and the run from there equals the
    offline simulation bit for bit (every node reset on the restart)."""
    session = make_session(arrangement=alone(interfaces.PLANT_NODE))
    states = session.record(interfaces.JOINT_STATES, JointState)
    session.start()
    session.run_until_sim_time(0.5, timeout_s=120)
    session.graph.kill(interfaces.PLANT_NODE, signal.SIGKILL)
    n_old = len(states)
    for node, topic in ((interfaces.BRIDGE_NODE, interfaces.JOINT_STATES),
                        (interfaces.CONTROLLER_NODE, interfaces.ENCODER_STATES),
                        (interfaces.TRAJECTORY_NODE, interfaces.JOINT_STATES)):
        wait_for_log(session, lambda node=node: node_lines(session, node), f'no {topic} for',
                     allow_dead=True)
    alive = {n for p in session.graph.nodes if p.alive() for n in p.nodes}
    assert alive == {interfaces.BRIDGE_NODE, interfaces.CONTROLLER_NODE,
                     interfaces.TRAJECTORY_NODE}
    session.restart(interfaces.PLANT_NODE)
    session.start_simulation(timeout_s=60)
    session.spin_until(lambda: len(states) > n_old + 1000, 120, 'the new plant to run')
    session.close()
    all_stamps, _, _ = joint_state_arrays(states.messages)
    restart_at = int(np.flatnonzero(all_stamps == 0)[-1])
    assert restart_at >= n_old - 50
    stamps, pos, _ = joint_state_arrays(states.messages[restart_at:])
    n = len(stamps)
    assert np.array_equal(stamps, np.arange(n) * 1_000_000)
    ref = offline(n / 1000.0)
    assert np.max(np.abs(pos - ref.position[:n])) <= 1e-9
    for node in (interfaces.BRIDGE_NODE, interfaces.CONTROLLER_NODE):
        assert 'plant restarted' in node_lines(session, node), node
    assert 'messages again after' in node_lines(session, interfaces.BRIDGE_NODE)
    assert 'Traceback' not in ''.join(logs_of(session, n) for n in alive)


# -- fuzzing the topics --------------------------------------------------------------------

def _stamp(msg, ns):
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(ns), 10 ** 9)


def fuzz_joint_states(rng, now_ns):
    """Random and adversarial JointStates, each invalid by content or by stamp."""
    names_pool = [['joint1', 'joint2'], ['joint2', 'joint1'], ['joint1', 'elbow'], [],
                  ['joint1'], ['joint1', 'joint2', 'joint3'], ['', ''], ['joint1', 'joint1']]
    bad_values = [math.nan, math.inf, -math.inf, 1e308, -1e308, 2e6]
    msg = JointState()
    msg.header.frame_id = 'fuzz'                    # so the probe can drop its own
    kind = rng.integers(6)
    msg.name = list(names_pool[rng.integers(len(names_pool))])
    n = len(msg.name)
    lengths = [n, n, max(0, n - 1), n + 1]

    def arr(valid):
        m = lengths[rng.integers(len(lengths))]
        vals = rng.normal(size=m) * 10.0 ** rng.integers(-3, 4)
        if not valid and m:
            vals[rng.integers(m)] = bad_values[rng.integers(len(bad_values))]
        return [float(v) for v in vals]
    msg.position, msg.velocity, msg.effort = arr(kind != 0), arr(kind != 1), arr(True)
    if kind in (0, 1):                              # content invalid, plausible stamp
        _stamp(msg, now_ns + int(rng.integers(-5, 5)) * 1_000_000)
    else:                                            # content may be valid: bad stamp
        msg.name, msg.position, msg.velocity = ['joint1', 'joint2'], [0.1, 0.2], [0.0, 0.0]
        choice = rng.integers(4)
        if choice == 0:
            _stamp(msg, now_ns + int(rng.integers(1, 999_999)))          # off the grid
        elif choice == 1:
            _stamp(msg, max(1, now_ns - int(rng.integers(2, 500))) // 1_000_000
                   * 1_000_000 or 1_000_000)                              # older
        elif choice == 2:
            # skips ahead, and far: the probe's view of now can lag the nodes by many
            # steps in a fast loop, and a stamp that happened to be some node's next one
            # would be exactly what no gate can tell from the plant's (README)
            _stamp(msg, now_ns + int(rng.integers(10_000, 100_000)) * 1_000_000)
        else:
            msg.header.stamp.sec = -int(rng.integers(1, 10))              # negative
    return msg


def fuzz_clock(rng, now_ns):
    msg = ClockMsg()
    choice = rng.integers(3)
    if choice == 0:
        ns = now_ns + int(rng.integers(1, 999_999))
    elif choice == 1:
        ns = now_ns + int(rng.integers(10_000, 100_000)) * 1_000_000     # far ahead
    else:
        ns = max(2_000_000, now_ns - int(rng.integers(2, 300)) * 1_000_000)
    msg.clock.sec, msg.clock.nanosec = divmod(ns, 10 ** 9)
    return msg


def fuzz_float(rng):
    pool = [math.nan, math.inf, -math.inf, 1e308, -1e308, 1e9, -300.0, 256.0e3, 5e4]
    value = pool[rng.integers(len(pool))]
    if rng.random() < 0.3:
        value = float(rng.choice([-1.0, 1.0]) * 10.0 ** rng.uniform(3.0, 300.0))
    return Float64(data=value)


def genuine(raw):
    """Whether a recorded joint_states came from the plant (the probe also hears its own
    fuzz: those carry frame_id 'fuzz')."""
    from twolink_core.wire.cdr import CdrError
    try:
        return JOINT_STATE_CODEC.decode(raw).frame_id == ''
    except CdrError:
        return False


def genuine_now_ns(rec):
    """Stamp of the newest joint_states the plant sent."""
    for raw in reversed(rec.raw[-2000:]):
        if genuine(raw):
            return header_stamp_ns(raw)
    return 0


def genuine_rate(rec, start_ns, end_ns):
    """Plant steps per second received by the probe between two monotonic times."""
    n = sum(1 for raw, t in zip(rec.raw, rec.received_ns)
            if start_ns <= t < end_ns and genuine(raw))
    return n / ((end_ns - start_ns) / 1e9)


def run_on(session, rec, seconds, timeout_s=60.0):
    """Spin until the plant's own joint_states (not the probe's fuzz, which the probe
    hears too) have advanced ``seconds`` of simulated time from now."""
    target = genuine_now_ns(rec) + int(seconds * 1e9)
    session.spin_until(lambda: genuine_now_ns(rec) >= target, timeout_s,
                       f'the plant to run on {seconds:g} s')


def fuzz(session, seconds, burst=50, pause_s=0.02, seed=1):
    """Bursts of ``burst`` messages on one topic at a time (sent back to back: more than
    ten times the 1 kHz loop rate while a burst lasts), every topic in turn, with a
    ``pause_s`` spin between bursts, for ``seconds``. Returns (sent, mean msg/s, burst
    msg/s)."""
    rng = np.random.default_rng(seed)
    js_topics = [interfaces.JOINT_STATES, interfaces.ENCODER_STATES, interfaces.REFERENCE]
    makers = [(session.publisher(t, JointState), 'js') for t in js_topics]
    makers += [(session.publisher(t, Float64), 'f') for t in interfaces.PWM + interfaces.VOLTAGE]
    from twolink_ros import qos
    makers.append((session.probe.create_publisher(ClockMsg, interfaces.CLOCK, qos.CLOCK),
                   'clock'))
    sent = 0
    burst_time = 0.0
    start = time.monotonic()
    i = 0
    while time.monotonic() - start < seconds:
        pub, kind = makers[i % len(makers)]
        i += 1
        now = genuine_now_ns(session.recorded[interfaces.JOINT_STATES])
        msgs = [fuzz_joint_states(rng, now) if kind == 'js' else
                fuzz_clock(rng, now) if kind == 'clock' else fuzz_float(rng)
                for _ in range(burst)]
        t0 = time.monotonic()
        for msg in msgs:
            pub.publish(msg)
        burst_time += time.monotonic() - t0
        sent += burst
        session.spin(pause_s)
    return sent, sent / (time.monotonic() - start), sent / max(burst_time, 1e-9)


def test_fuzz_on_every_topic_leaves_the_lockstep_run_identical(make_session):
    """Random and adversarial messages on every subscribed topic (NaN, inf, 1e308, empty
    and mismatched arrays, unknown or repeated names, stamps off the grid, older,
    skipping ahead or negative, /clock from nowhere), in bursts far above the loop rate:
    no node dies, every message is rejected, and the run equals the undisturbed one."""
    session = make_session()
    states = session.record(interfaces.JOINT_STATES, JointState)
    session.start()
    session.run_until_sim_time(0.3, timeout_s=60)
    t0 = time.monotonic_ns()
    wait_for_more(session, states, 1000)       # the undisturbed pace, for the figure
    t1 = time.monotonic_ns()
    sent, per_s, burst_rate = fuzz(session, 3.0)
    t2 = time.monotonic_ns()
    rate_before = genuine_rate(states, t0, t1)
    rate_during = genuine_rate(states, t1, t2)
    # every node still answers after the fuzz: the loop runs on
    run_on(session, states, 0.5)
    assert not session.graph.dead()
    session.close()
    stamps, pos, _ = joint_state_arrays([m for m in states.messages
                                         if m.header.frame_id != 'fuzz'])
    n = len(stamps)
    assert np.array_equal(stamps, np.arange(n) * 1_000_000)
    ref = offline(n / 1000.0)
    assert np.max(np.abs(pos - ref.position[:n])) <= 1e-9
    logs = ''.join(open(p.log_path).read() for p in session.graph.nodes)
    for needle in ('not finite', 'expected [', 'values for', 'out of range', 'outside',
                   'not on the', 'older than', 'skips', 'negative', 'publishers on'):
        assert needle in logs, needle
    assert 'Traceback' not in logs
    figure('fuzz_messages', sent)
    figure('fuzz_mean_msgs_per_s', int(per_s))
    figure('fuzz_burst_msgs_per_s', int(burst_rate))
    figure('fuzz_loop_rate_before_steps_per_s', int(rate_before))
    figure('fuzz_loop_rate_during_steps_per_s', int(rate_during))
    # the rates are figures for the README, not pass/fail (they depend on the machine)
    assert rate_during > 0, 'the loop stopped under the fuzz'


@pytest.mark.wallclock
def test_fuzz_in_realtime_keeps_the_plant_on_the_wall_clock(make_session):
    """The same fuzz against a realtime graph: no node dies, the plant keeps stepping on its
    timer whatever arrives (its pace against the wall clock is printed). Its control
    quality is not compared: realtime runs on this 2-core machine already differ from
    run to run by more than any useful band (README, realtime findings)."""
    session = make_session(overrides=['timing.mode:=realtime'])
    states = session.record(interfaces.JOINT_STATES, JointState)
    session.start()
    session.run_until_sim_time(0.5, timeout_s=60)
    t0 = time.monotonic_ns()
    wait_for_more(session, states, 1000)       # the undisturbed pace, for the figure
    t1 = time.monotonic_ns()
    sent, _, _ = fuzz(session, 2.0, seed=2)
    t2 = time.monotonic_ns()
    figure('realtime_fuzz_messages', sent)
    run_on(session, states, 0.3)
    assert not session.graph.dead()
    session.close()
    pace_quiet = genuine_rate(states, t0, t1) / 1000.0
    pace_fuzzed = genuine_rate(states, t1, t2) / 1000.0
    stamps, _, _ = joint_state_arrays([m for m in states.messages
                                       if m.header.frame_id != 'fuzz'])
    assert np.array_equal(stamps, np.arange(len(stamps)) * 1_000_000)
    figure('realtime_pace_quiet', round(pace_quiet, 3))
    figure('realtime_pace_fuzzed', round(pace_fuzzed, 3))
    assert pace_fuzzed > 0, 'the plant stopped under the fuzz'   # the pace is a figure
    logs = ''.join(open(p.log_path).read() for p in session.graph.nodes)
    assert 'Traceback' not in logs


# -- parameters ------------------------------------------------------------------------------
