"""Safety and bad input: watchdog, message floods, start-up parameters, shutdown."""
import math
import os
import signal
import subprocess
import time

import numpy as np
import pytest
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from graph_helpers import alone
from graph_helpers import figure
from graph_helpers import joint_state_arrays
from graph_helpers import offline
from graph_helpers import wait_for_log
from twolink_core import interfaces
from twolink_core.wire.cdr import decode_float64
from twolink_core.wire.cdr import header_stamp_ns
from twolink_runner.processes import executable_path
from twolink_runner.processes import graph_env

pytestmark = pytest.mark.ros
INJECTED_SEC = 999_999


@pytest.mark.wallclock                      # a watchdog of 0.25-0.3 s
@pytest.mark.parametrize('mode,timeout_s', [('realtime', 0.25), ('lockstep', 0.3)])
def test_killing_the_controller_ends_in_zero_volts_from_the_watchdog(make_session, mode,
                                                                     timeout_s):
    name = 'command_timeout_s' if mode == 'realtime' else 'lockstep_timeout_s'
    # the controller alone, so it alone is killed; in realtime the plant keeps its own
    # process too, as the mode's default arrangement has it; processes at realtime
    # priority would leave this test's probe nothing of two cores, so normal scheduling
    arrangement = (alone(interfaces.CONTROLLER_NODE, interfaces.PLANT_NODE)
                   if mode == 'realtime' else alone(interfaces.CONTROLLER_NODE))
    session = make_session(overrides=[f'timing.mode:={mode}', f'timing.{name}:={timeout_s}',
                                      'timing.realtime_priority:=0'],
                           arrangement=arrangement)
    volts = [session.record(t, Float64) for t in interfaces.VOLTAGE]
    states = session.record(interfaces.JOINT_STATES, JointState)
    session.start()
    session.run_until_sim_time(1.0, timeout_s=60)
    assert any(abs(m.data) > 0.5 for m in volts[0].messages), 'never drove the motor'
    killed_at = time.monotonic_ns()
    killed_at_wall = time.time()
    sim_at_kill_ns = states.last_stamp_ns()
    session.graph.kill(interfaces.CONTROLLER_NODE, signal.SIGKILL)

    scanned = {rec.topic: [0, None] for rec in volts}     # [next index, first 0 V at]

    def zero_from(rec):
        """Probe receive time of the first 0 V after the last non-zero command (a watchdog
        already tripped before the kill under load counts: it is 0 V too). Incremental:
        spin_until asks after every probe callback, and rescanning every sample then
        slowed the probe seconds behind the loop."""
        state = scanned[rec.topic]
        for k in range(state[0], len(rec.raw)):
            if decode_float64(rec.raw[k]) != 0.0:
                state[1] = None
            elif state[1] is None:
                state[1] = rec.received_ns[k]
        state[0] = len(rec.raw)
        return state[1]
    # wait for delivery, which a loaded machine can delay by a DDS stall
    session.spin_until(lambda: all(zero_from(r) is not None for r in volts), 10.0,
                       '0 V on both joints', allow_dead=True)
    # the plant runs on for 0.3 s more of its time, and no command but 0 V comes
    n_before = len(states)
    session.spin_until(lambda: states.last_stamp_ns() >= sim_at_kill_ns + 300_000_000
                       and len(states) > n_before, 60, 'the plant to run on',
                       allow_dead=True)
    def bridge_log():
        return open(session.graph.node(interfaces.BRIDGE_NODE).log_path).read()
    for j, rec in enumerate(volts):
        assert rec.messages[-1].data == 0.0, f'{rec.topic}: last command not 0 V'
        # the bridge's watchdog holds it (its log names the joint and the timeout; a
        # joint already at 0 V counts for the probe before the trip is logged)
        wait_for_log(session, bridge_log,
                     f'no command on {interfaces.PWM[j]} for {timeout_s:g} s', 10.0,
                     allow_dead=True)
        # how soon after the kill is a figure, not a pass mark: the watchdog's own
        # timing (trips at the timeout, not before) is pacing.CommandWatchdog's unit
        # test; in the graph it adds however long the machine keeps the bridge from
        # running (measured: 0.25-0.34 s alone, 3.6 s beside another test). As the
        # probe received it, or as the bridge logged the trip (its own clock)
        delays = [(zero_from(rec) - killed_at) / 1e9]
        for line in bridge_log().splitlines():
            if f'no command on {interfaces.PWM[j]}' in line:
                stamp = float(line.split('[')[2].split(']')[0])
                if stamp > killed_at_wall:
                    delays.append(stamp - killed_at_wall)
        figure(f'controller_kill_{mode}_{rec.topic.rsplit("/", 2)[-2]}_0v_after_s',
               round(min(delays), 3))
    assert [p.name for p in session.graph.dead()] == [interfaces.CONTROLLER_NODE]


def bad_joint_states():
    """Adversarial JointState messages: each must be rejected."""
    out = []
    for names, pos, vel, eff in (
            (['joint1', 'joint2'], [math.nan, 0.0], [0.0, 0.0], []),
            (['joint1', 'joint2'], [0.0, math.inf], [0.0, 0.0], []),
            (['joint1', 'joint2'], [1e308, 0.0], [0.0, 0.0], []),
            (['joint1', 'joint2'], [0.0], [0.0, 0.0], []),
            (['joint1', 'elbow'], [0.0, 0.0], [0.0, 0.0], []),
            ([], [], [], []),
            (['joint1', 'joint2', 'joint3'], [0.0, 0.0, 0.0], [0.0] * 3, []),
            (['joint1', 'joint2'], [0.0, 0.0], [0.0, -math.inf], [0.0, 0.0])):
        msg = JointState()
        msg.header.stamp.sec = INJECTED_SEC         # marks ours in the probe's record
        msg.name, msg.position, msg.velocity, msg.effort = names, pos, vel, eff
        out.append(msg)
    return out


def test_bad_message_flood_is_rejected_and_does_not_disturb_the_loop(make_session):
    """A flood of invalid messages on every subscribed topic, mid-run: no node dies,
    and the lockstep run stays identical to the undisturbed offline simulation."""
    session = make_session()
    states = session.record(interfaces.JOINT_STATES, JointState)
    targets = [interfaces.JOINT_STATES, interfaces.ENCODER_STATES, interfaces.REFERENCE]
    js_pubs = [session.publisher(t, JointState) for t in targets]
    f_pubs = [session.publisher(t, Float64) for t in interfaces.PWM + interfaces.VOLTAGE]
    session.start()
    session.run_until_sim_time(0.3, timeout_s=60)
    bad_floats = [math.nan, math.inf, -math.inf, 1e308, -1e9, 256.0e3]
    end = time.monotonic() + 2.0
    sent = 0
    while time.monotonic() < end:
        for pub in js_pubs:
            for msg in bad_joint_states():
                pub.publish(msg)
                sent += 1
        for pub in f_pubs:
            for value in bad_floats:
                pub.publish(Float64(data=value))
                sent += 1
        session.spin(0.005)
    assert sent > 1000

    def plant_now_ns():
        for raw in reversed(states.raw):
            stamp = header_stamp_ns(raw)
            if stamp // 1_000_000_000 != INJECTED_SEC:
                return stamp
        return 0
    target = plant_now_ns() + 500_000_000
    session.spin_until(lambda: plant_now_ns() >= target, 60,       # the loop runs on
                       '0.5 s more of the plant after the flood')
    assert not session.graph.dead()
    session.close()
    plant_msgs = [m for m in states.messages if m.header.stamp.sec != INJECTED_SEC]
    stamps, pos, _ = joint_state_arrays(plant_msgs)
    n = len(stamps)
    assert np.array_equal(stamps, np.arange(n) * 1_000_000)
    ref = offline(n / 1000.0)
    assert np.max(np.abs(pos - ref.position[:n])) <= 1e-9
    logs = ''.join(open(p.log_path).read() for p in session.graph.nodes)
    for needle in ('not finite', 'expected [', 'values for', 'outside'):
        assert needle in logs, needle
    assert 'Traceback' not in logs


def test_two_graphs_in_different_namespaces_do_not_cross_talk(make_session):
    """/arm_a runs PID alone, /arm_b the default: each equals its own offline run."""
    from twolink_core.control.controller import ControllerConfig
    a = make_session(namespace='/arm_a', overrides=['controller.mode:=pid'])
    b = make_session(namespace='/arm_b')
    rec_a = a.record(interfaces.JOINT_STATES, JointState)
    rec_b = b.record(interfaces.JOINT_STATES, JointState)
    # both graphs up and every probe matched before either plant is released; each
    # loop's first second is recorded while its probe spins, with the other graph's
    # nodes up (b's during a's second, a's still running during b's)
    a.start(start_simulation=False)
    b.start(start_simulation=False)
    a.start_simulation()
    a.run_until_sim_time(1.0, timeout_s=120)
    b.start_simulation()
    b.run_until_sim_time(1.0, timeout_s=120)
    a.close()
    b.close()
    sa, pa, _ = joint_state_arrays(rec_a.messages)
    sb, pb, _ = joint_state_arrays(rec_b.messages)
    ka, kb = sa // 1_000_000, sb // 1_000_000              # plant steps
    # the probe, which nothing paces, can miss samples under load (two graphs on two
    # cores); every sample it got equals the offline run at that step
    for k in (ka, kb):
        seen = k[k <= 1000]
        assert k[-1] >= 1000 and len(seen) >= 500 and np.all(np.diff(seen) > 0), \
            (len(seen), seen[:5])
    ref_a = offline(1.001, controller=ControllerConfig(mode='pid')).position
    ref_b = offline(1.001).position
    keep_a, keep_b = ka <= 1000, kb <= 1000
    assert np.max(np.abs(pa[keep_a] - ref_a[ka[keep_a]])) <= 1e-9
    assert np.max(np.abs(pb[keep_b] - ref_b[kb[keep_b]])) <= 1e-9
    _, ia, ib = np.intersect1d(ka, kb, return_indices=True)
    assert np.max(np.abs(pa[ia] - pb[ib])) > 1e-3          # they really differ


@pytest.mark.parametrize('package,exe,arg,needle', [
    ('twolink_plant', 'plant', 'robot.arm.link1_length_m:=-0.2', 'robot.arm.link1_length_m'),
    ('twolink_plant', 'plant', 'timing.control_rate_hz:=300.0', 'timing.control_rate_hz'),
    ('twolink_control', 'controller', 'controller.joint1.antiwindup_strategy:=magic',
     'controller.joint1.antiwindup_strategy'),
    ('twolink_control', 'controller', 'controller.joint1.pp:=1.0', 'controller.joint1.pp'),
    ('twolink_control', 'driver_bridge', 'robot.encoder.counts_per_rev:=0',
     'robot.encoder.counts_per_rev'),
    ('twolink_trajectory', 'trajectory_generator', 'trajectory.kind:=spiral',
     'trajectory.kind'),
])
def test_invalid_startup_parameter_stops_the_node_naming_it(domain_id, package, exe, arg,
                                                            needle):
    from twolink_runner.processes import default_params_file
    cmd = [executable_path(package, exe), '--ros-args', '--params-file',
           default_params_file(), '-p', arg]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=60,
                         env=graph_env(domain_id))
    assert res.returncode != 0
    out = res.stdout + res.stderr
    assert needle in out and 'Traceback' not in out, out


@pytest.mark.parametrize('arrangement', ['composed', 'isolated'])
def test_sigterm_and_sigint_end_every_node_cleanly(make_session, arrangement):
    session = make_session(arrangement=arrangement)
    session.record(interfaces.JOINT_STATES, JointState)
    session.start()
    session.run_until_sim_time(0.2, timeout_s=60)
    half = session.graph.nodes[:2]
    for proc in half:
        os.kill(proc.pid, signal.SIGTERM)
    for proc in half:
        assert proc.popen.wait(timeout=10) == 0
    codes = session.close()                              # SIGINT for the rest
    assert all(code == 0 for code in codes.values()), codes
    logs = ''.join(open(p.log_path).read() for p in session.graph.nodes)
    assert 'Traceback' not in logs


def test_twolink_up_runs_and_leaves_no_process_behind(domain_id, tmp_path):
    env = graph_env(domain_id)
    res = subprocess.run(['twolink', 'up', '--duration', '0.5', '--log-dir', str(tmp_path)],
                         capture_output=True, text=True, timeout=120, env=env)
    assert res.returncode == 0, res.stderr
    pids = [int(part.split('[')[1].split(']')[0]) for part in
            res.stderr.split('stopped ')[1].split(', ')]
    assert len(pids) == 1                             # lockstep: the loop composed
    for pid in pids:
        assert not os.path.exists(f'/proc/{pid}'), pid
    # Ctrl-C in the middle of a run
    proc = subprocess.Popen(['twolink', 'up', '--log-dir', str(tmp_path / 'b')],
                            stderr=subprocess.PIPE, text=True, env=env)
    children = []
    try:
        deadline = time.monotonic() + 90
        line = ''
        while 'running' not in line and time.monotonic() < deadline:
            line = proc.stderr.readline()
        children = [int(x.split('=')[1]) for x in line.split('(')[1].split(')')[0].split(', ')]
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=90) == 0
        for pid in children:
            assert not os.path.exists(f'/proc/{pid}'), pid
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stderr.close()
        for pid in children:                     # never leave a graph behind for others
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass


def test_nodes_die_with_a_killed_runner(domain_id, tmp_path):
    """Even a SIGKILLed `twolink up` leaves no node behind (PR_SET_PDEATHSIG)."""
    proc = subprocess.Popen(['twolink', 'up', '--log-dir', str(tmp_path)],
                            stderr=subprocess.PIPE, text=True, env=graph_env(domain_id))
    children = []
    try:
        line = ''
        deadline = time.monotonic() + 90
        while 'running' not in line and time.monotonic() < deadline:
            line = proc.stderr.readline()
        children = [int(x.split('=')[1]) for x in line.split('(')[1].split(')')[0].split(', ')]
        proc.kill()
        proc.wait(timeout=30)
        deadline = time.monotonic() + 15
        while time.monotonic() < deadline and any(os.path.exists(f'/proc/{p}')
                                                  for p in children):
            time.sleep(0.2)
        assert not [p for p in children if os.path.exists(f'/proc/{p}')]
    finally:
        proc.stderr.close()
        for pid in children:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
