"""One graph on two hosts: `twolink up --nodes` in two network namespaces joined by a veth
pair that each test makes and removes (needs root; skipped, with the reason, without).

Host a runs the plant, the driver bridge and the recorder; host b the controller and the
trajectory generator; discovery on the subnet (``--network``). The namespaces hold only
their loopback and the veth, with no default route: nothing else can be contacted.
Figures are printed as ``FIGURE name=value`` for the README's reliability table.
"""
import os
import re
import signal
import subprocess
import time

import numpy as np
import pytest

from graph_helpers import clean_starts
from graph_helpers import figure
from graph_helpers import integral_of_a_fresh_pid
from graph_helpers import offline
from graph_helpers import wait_for_text
from twolink_core import interfaces
from twolink_runner.faults import timed_fault
from twolink_runner.netns import TwoHosts
from twolink_runner.netns import available

REASON = available()
pytestmark = [pytest.mark.ros, pytest.mark.wallclock,
              pytest.mark.skipif(REASON is not None, reason=str(REASON)),
              pytest.mark.timeout(240)]
HOST_A = 'plant,driver_bridge,recorder'
HOST_B = 'controller,trajectory'
BRIDGE_STATS = re.compile(r'realtime stats: samples=(\d+) unanswered=(\d+) '
                          r'latency_p50_ms=([\d.]+) latency_p99_ms=([\d.]+)')
PROGRESS = re.compile(r'^  sim +([\d.]+) s ', re.MULTILINE)    # `twolink up --duration`


@pytest.fixture
def hosts():
    pair = TwoHosts().create()
    yield pair
    pair.close()


class Run:
    """`twolink up` on both hosts, with logs and the bag in ``folder``."""

    def __init__(self, hosts, folder, domain_id, mode, duration_s, extra_b=(), extra=()):
        self.hosts, self.folder = hosts, folder
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
        common = ['twolink', 'up', '--network', '--mode', mode, *extra]
        if duration_s is not None:
            common += ['--duration', str(duration_s)]
        self.bag = str(folder / 'bag')
        self.out = {h: str(folder / f'{h}.out') for h in 'ab'}
        self.procs = {
            'a': hosts.start('a', [*common, '--nodes', HOST_A, '--record', self.bag,
                                   '--log-dir', str(folder / 'a')], self.out['a'], env),
            'b': hosts.start('b', [*common, '--nodes', HOST_B, '--log-dir',
                                   str(folder / 'b'), *extra_b], self.out['b'], env)}

    def output(self, host):
        with open(self.out[host]) as stream:
            return stream.read()

    def log(self, host):
        folder = self.folder / host
        return ''.join(p.read_text() for p in sorted(folder.glob('*.log')))

    def wait_for(self, host, needle, timeout_s=90.0):
        end = time.monotonic() + timeout_s
        while needle not in self.output(host):
            assert time.monotonic() < end, f'host {host}: no {needle!r}:\n{self.output(host)}'
            assert self.procs[host].poll() is None, self.output(host)
            time.sleep(0.05)

    def wait_for_sim(self, host, seconds, timeout_s=90.0):
        """Until the host's `twolink up` reports simulated time past ``seconds`` (its
        progress line, about once a second of wall time)."""
        end = time.monotonic() + timeout_s
        while not any(float(s) >= seconds for s in PROGRESS.findall(self.output(host))):
            assert time.monotonic() < end, f'host {host}: sim not at {seconds} s:\n' \
                                            f'{self.output(host)}'
            assert self.procs[host].poll() is None, self.output(host)
            time.sleep(0.05)

    def node_pids(self, host):
        """Pids of the node processes `twolink up` reported on a host."""
        line = self.output(host).split('graph matched and running (')[1].split(')')[0]
        return [int(item.rsplit('=', 1)[1]) for item in line.split(', ')]

    def finish(self, timeout_s=120.0):
        codes = {h: p.wait(timeout_s) for h, p in self.procs.items()}
        assert codes == {'a': 0, 'b': 0}, (self.output('a'), self.output('b'))

    def stop(self, timeout_s=60.0):
        """Ctrl-C to both hosts' `twolink up`; each exits 0 within ``timeout_s``, or the
        test fails with where its threads are (Python stacks, and native ones with gdb:
        a runner once did not stop within 60 s in CI, and nothing said where it was)."""
        for proc in self.procs.values():
            proc.send_signal(signal.SIGINT)
        codes = {}
        for host, proc in self.procs.items():
            try:
                codes[host] = proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                from twolink_runner.stacks import native_stacks
                from twolink_runner.stacks import python_stacks
                where = python_stacks(proc.pid, self.out[host]) + native_stacks(proc.pid)
                pytest.fail(f'host {host}: `twolink up` still running {timeout_s:g} s '
                            f'after Ctrl-C; its threads:\n{where}\n{self.output(host)}')
        assert codes == {'a': 0, 'b': 0}, (self.output('a'), self.output('b'))

    def bag_data(self):
        from twolink_analysis.bagread import read_bag
        return read_bag(self.bag)


def test_the_namespaces_hold_only_loopback_and_the_veth(hosts):
    for h in 'ab':
        assert hosts.interfaces(h) == sorted(['lo', hosts.veth[h]])
        assert 'default' not in hosts.routes(h)


#: the lockstep timeout of the outage test [s]: what the test is about is that simulated
#: time waits for what reliable DDS holds back, so the timeout (2 s by default) must not
#: end the wait however long a starved machine takes to bring the link back and repair
LOCKSTEP_OUTAGE_TIMEOUT_S = 20.0


def test_lockstep_across_hosts_equals_offline_through_a_1_s_link_outage(hosts, tmp_path,
                                                                       domain_id):
    """The veth down for 1 s mid-run: in lockstep simulated time waits (the lockstep
    timeout is longer), reliable DDS delivers what was held back, and the run goes on
    where it stopped: the recorded run equals the offline simulation bit for bit."""
    run = Run(hosts, tmp_path, domain_id, 'lockstep', 4.0,
              extra=['--set', f'timing.lockstep_timeout_s:={LOCKSTEP_OUTAGE_TIMEOUT_S:g}'])
    run.wait_for('a', 'graph matched')
    run.wait_for_sim('a', 1.0)                  # mid-run (4 s); not a wall-clock wait
    outage_s = timed_fault(lambda: hosts.link(False), lambda: hosts.link(True), 1.0)
    figure('multi_host_lockstep_outage_s', round(outage_s, 3))
    run.finish()
    log_a, log_b = run.log('a'), run.log('b')
    assert 'Traceback' not in log_a + log_b
    # a step the watchdogs answered with 0 V is not the offline run: say so, and why
    timed_out = [line for line in (log_a + log_b).splitlines()
                 if any(needle in line for needle in ('watchdog: no command',
                                                      'stepping with 0 V', 'stepping on'))]
    assert not timed_out, (outage_s, timed_out)
    js = run.bag_data().find(interfaces.JOINT_STATES)
    n = len(js.stamp)
    assert n == 4001 and np.array_equal(js.stamp, np.arange(n) * 1_000_000)
    assert np.array_equal(js.fields['position'], offline(n / 1000.0).position[:n])
    # the outage held a step for the 1 s the link was down, and not much longer
    wait_ms = float(re.search(r'longest_wait_ms=([\d.]+)', log_a).group(1))
    assert wait_ms > 900.0, log_a
    figure('multi_host_lockstep_outage_longest_step_wait_ms', wait_ms)


def test_realtime_link_outage_gives_0_v_then_resumes_bumpless(hosts, tmp_path, domain_id):
    # 9 s: the arm falls at 0 V through the outage (60 deg in 1 s, seen) and the loop
    # needs about 1.5 s after the link is back to bring it up again (the backlog DDS
    # delivers first can trip the watchdog once more): with 6 s the run could end before
    # it had, beside a busy core
    run = Run(hosts, tmp_path, domain_id, 'realtime', 9.0)
    run.wait_for('a', 'graph matched')
    run.wait_for('b', 'graph matched')
    # the event: the loop closed (the controller's first sample from a clean state); then
    # the fault's schedule, in wall-clock time as realtime's simulated time is (the
    # runner's own view of /clock, at normal priority beside the loop's, lags seconds):
    # 2 s of control, for the arm to reach its set point, then 1 s without the link
    wait_for_text(lambda: run.log('b'), 'first control sample', 60.0)
    for pwm in interfaces.PWM:                # and its commands reached host a's bridge
        wait_for_text(lambda: run.log('a'), f'{pwm}: first command', 30.0)
    time.sleep(2.0)                                   # the fault's schedule, not a wait
    hosts.link(False)
    down_ns = time.time_ns()
    time.sleep(1.0)
    hosts.link(True)
    up_ns = time.time_ns()
    run.finish()
    log_a, log_b = run.log('a'), run.log('b')
    bag = run.bag_data()
    # both joints held 0 V from the bridge's watchdog during the outage; how soon after
    # the link went down is a figure (below), not a pass mark: the watchdog's timing is
    # pacing.CommandWatchdog's unit test, and here it adds however long the machine
    # keeps the bridge from running
    trip_s = zero_volts_after(log_a, down_ns / 1e9)
    # (after the outage: a stall at start-up can trip and resume the watchdog before it)
    resumed = [line for line in lines_since(log_a, down_ns / 1e9).splitlines()
               if 'commands resumed' in line]
    assert resumed, log_a
    resume_s = stamp_of(resumed[0]) - up_ns / 1e9
    # bumpless: the controller restarted from a clean state after the gap
    starts = clean_starts(log_b)
    assert len(starts) >= 2, log_b
    stamp, terms = starts[-1]
    assert stamp > starts[0][0] + 2_000_000_000       # a start after the outage
    from twolink_core.control.pid import PidGains
    kd = PidGains().d
    for j in (0, 1):
        assert integral_of_a_fresh_pid(terms, j, kd) == pytest.approx(terms['i'][j],
                                                                      abs=1e-12)
    js = bag.find(interfaces.JOINT_STATES)
    ref = bag.find(interfaces.REFERENCE)
    # how close the loop holds again is a figure: in realtime it depends on how much of
    # its 1 kHz the machine delivers (one realtime graph keeps both cores busy here)
    final_error = np.degrees(np.abs(js.fields['position'][-1] - ref.fields['position'][-1]))
    assert np.all(np.isfinite(final_error)), final_error
    stats = BRIDGE_STATS.search(log_a)
    assert stats
    figure('multi_host_realtime_latency_p50_ms', stats.group(3))
    figure('multi_host_realtime_latency_p99_ms', stats.group(4))
    figure('multi_host_realtime_outage_0v_after_s', round(trip_s, 3))
    figure('multi_host_realtime_resumed_after_link_up_s', round(resume_s, 3))
    figure('multi_host_realtime_final_error_deg', np.round(final_error, 3).tolist())


def stamp_of(line):
    """The wall-clock stamp [s] of a ROS log line (``[LEVEL] [stamp] [node]: text``)."""
    return float(line.split('[')[2].split(']')[0])


def wait_for_line(read, needle, timeout_s):
    """:func:`wait_for_text`, then the first line of ``read()`` holding ``needle``."""
    wait_for_text(read, needle, timeout_s)
    return next(line for line in read().splitlines() if needle in line)


def lines_since(log, since):
    """The lines of a ROS log stamped after ``since`` (wall clock): what a node wrote
    after an event, never a line from before it (a continuation line goes with its
    line)."""
    kept, keep = [], False
    for line in log.splitlines():
        if line.startswith('['):
            keep = stamp_of(line) > since
        if keep:
            kept.append(line)
    return '\n'.join(kept)


def zero_volts_after(log, fault_at):
    """Seconds from ``fault_at`` (wall clock) until host a's bridge held 0 V on both
    joints, from its log: a watchdog trip per joint, ``commands resumed`` when a joint's
    commands came back. A joint already tripped at the fault (a stall on a loaded machine
    just before it) held 0 V from the start: 0 for that joint."""
    events = []                               # (stamp, joint, tripped)
    for line in log.splitlines():
        text = line.split(']: ', 1)[-1]
        if text.startswith('watchdog: no command on '):
            joint, tripped = text.split(' on ')[1].split('/')[0], True
        elif text.endswith(': commands resumed'):
            joint, tripped = text.split('/')[0], False
        else:
            continue
        events.append((stamp_of(line), joint, tripped))
    events.sort()
    held = {}
    for stamp, joint, tripped in events:
        if stamp <= fault_at:
            held[joint] = 0.0 if tripped else None
        elif tripped and held.get(joint) is None:
            held[joint] = stamp - fault_at
    assert len(held) == 2 and None not in held.values(), log
    return max(held.values())


def test_a_host_killed_the_other_warns_and_holds_safe(hosts, tmp_path, domain_id):
    """kill -9 of host b's nodes: host a's bridge gives 0 V within its timeout and warns,
    host a runs on; host b's `twolink up --respawn` starts them again and control
    resumes. Then kill -9 of host a's nodes: host b's controller warns that its inputs
    stopped and stays up, sending nothing."""
    # normal scheduling: at SCHED_FIFO, host a's plant took a core or more in publish()
    # after the kill, and the respawned process, at normal priority, then took 20-47 s
    # to start beside a busy core (30-63 s a test; 15-17 s without FIFO). What this test
    # is about, the warning, the hold and the respawn, needs no realtime priority
    run = Run(hosts, tmp_path, domain_id, 'realtime', None, extra_b=['--respawn'],
              extra=['--set', 'timing.realtime_priority:=0'])
    run.wait_for('a', 'graph matched')
    run.wait_for('b', 'graph matched')
    wait_for_text(lambda: run.log('b'), 'first control sample', 30.0)
    # the loop closed through host a: its bridge has forwarded a command of each joint
    # (b's first sample alone is not enough: under load b was once killed before its
    # first commands reached a, so a's watchdog never armed, never tripped, and
    # 'commands resumed' never came)
    for pwm in interfaces.PWM:
        wait_for_text(lambda: run.log('a'), f'{pwm}: first command', 30.0)
    killed_at = time.time()
    for pid in run.node_pids('b'):
        os.kill(pid, signal.SIGKILL)
    run.wait_for('b', 'respawned')
    # the respawned controller's commands reached host a, each joint's after its first
    # sample (it logs that line before it publishes): a bridge that tripped and resumed
    # in a stall at start-up has the line already (CI once went on at once, killed host a
    # before b's new controller had any input, and that controller, never having had a
    # message, rightly never warned), and on a starved machine the dead controller's last
    # commands, delivered late, resumed it 79 ms after the kill. A hang detector, not a
    # bound (the respawn's time is the figure below)
    first = wait_for_line(lambda: lines_since(run.log('b'), killed_at),
                          'first control sample', 150.0)
    for pwm in interfaces.PWM:
        wait_for_text(lambda: lines_since(run.log('a'), stamp_of(first)),
                      f'{pwm}: commands resumed', 150.0)
    log_a = run.log('a')
    zero_after_s = zero_volts_after(log_a, killed_at)    # a figure (see the outage test)
    assert run.procs['a'].poll() is None and 'exited' not in run.output('a')
    figure('multi_host_killed_host_0v_after_s', round(zero_after_s, 3))
    resumed = [line for line in lines_since(log_a, stamp_of(first)).splitlines()
               if 'commands resumed' in line]
    figure('multi_host_kill_to_respawned_control_s',
           round(stamp_of(resumed[0]) - killed_at, 3))
    # now host a's nodes: host b's controller warns, and its process stays up
    a_killed_at = time.time()
    for pid in run.node_pids('a'):
        os.kill(pid, signal.SIGKILL)
    run.wait_for('a', 'exited')
    wait_for_text(lambda: lines_since(run.log('b'), a_killed_at),
                  'no encoder/joint_states for', 10.0)
    assert 'exited' not in run.output('b').rsplit('respawned', 1)[-1]
    run.stop()
