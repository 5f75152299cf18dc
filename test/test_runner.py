"""Arrangements, the container and the supervisor: composition changes nothing but
speed, a node's death does not end the graph, and --respawn brings it back."""
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
import types

import numpy as np
import pytest
from sensor_msgs.msg import JointState

from graph_helpers import alone
from graph_helpers import joint_state_arrays
from graph_helpers import offline
from twolink_core import interfaces
from twolink_ros.process import StopSignals
from twolink_ros.process import process_priority
from twolink_runner.processes import Supervisor
from twolink_runner.processes import executable_path
from twolink_runner.processes import graph_env

pytestmark = pytest.mark.ros


@pytest.mark.parametrize('arrangement', [
    'isolated', 'plant,driver_bridge+controller+trajectory_generator',
    'driver_bridge+plant,controller+trajectory_generator'])
def test_every_arrangement_equals_the_offline_simulation(make_session, arrangement):
    """Lockstep is bit-identical to the offline loop whichever nodes share a process
    (the default, everything composed, is tested in test_graph_lockstep)."""
    session = make_session(arrangement=arrangement)
    states = session.record(interfaces.JOINT_STATES, JointState)
    session.start()
    assert len(session.graph.nodes) == len(session.processes())
    if arrangement == 'isolated':
        # a node that stops answering can show where it is (a service timeout asks for
        # its stacks), and being asked mid-run leaves the run as it was
        stacks = session.stacks_of(interfaces.CONTROLLER_NODE)
        assert 'in spin_nodes' in stacks and 'in run_nodes' in stacks, stacks
    session.run_until_sim_time(1.0, timeout_s=120)
    session.close()
    stamps, pos, vel = joint_state_arrays(states.messages)
    n = len(stamps)
    assert n >= 1000 and np.array_equal(stamps, np.arange(n) * 1_000_000)
    ref = offline(n / 1000.0)
    assert np.array_equal(pos, ref.position[:n]) and np.array_equal(vel, ref.velocity[:n])


def test_container_refuses_a_bad_node_list(domain_id):
    exe = executable_path(*interfaces.CONTAINER)
    for nodes, needle in (('plant,planet', "unknown node 'planet'"),
                          ('plant,plant', 'named twice'), ('', 'no node')):
        res = subprocess.run([exe, '--nodes', nodes, '--ros-args'], capture_output=True,
                             text=True, timeout=60, env=graph_env(domain_id))
        assert res.returncode == 2, res
        assert needle in res.stderr and len(res.stderr.strip().splitlines()) == 1, res.stderr


RAISING_NODES = textwrap.dedent('''
    import sys
    from rclpy.node import Node
    from twolink_ros.process import run_nodes

    class Fine(Node):
        def __init__(self):
            super().__init__('fine')

    class Raises(Node):
        def __init__(self):
            super().__init__('raises')
            self.create_timer(0.05, self.tick)

        def tick(self):
            raise ValueError('a bug in a callback')

    factories = [Raises] if sys.argv[1] == 'alone' else [Fine, Raises]
    sys.exit(run_nodes(factories, ['x']))
''')


@pytest.mark.parametrize('arrangement', ['alone', 'composed'])
def test_an_error_in_a_callback_ends_the_process_in_every_arrangement(domain_id, tmp_path,
                                                                        arrangement):
    script = tmp_path / 'raising.py'
    script.write_text(RAISING_NODES)
    res = subprocess.run([sys.executable, str(script), arrangement], capture_output=True,
                         text=True, timeout=60, env=graph_env(domain_id))
    assert res.returncode == 1
    assert 'ValueError: a bug in a callback' in res.stderr and 'Traceback' in res.stderr


STOPPING_NODE = textwrap.dedent('''
    import rclpy
    from std_msgs.msg import Float64
    from twolink_ros import qos
    from twolink_ros.node_support import CountingNode
    from twolink_ros.process import run_nodes

    class Stops(CountingNode):
        def __init__(self):
            super().__init__('stops')
            self.pub = self.create_counted_publisher(Float64, 'x', qos.LOOP)
            self.create_timer(0.01, self.tick)
            self.ticks = 0

        def tick(self):
            self.ticks += 1
            if self.ticks == 1:
                print('spinning', flush=True)

        def destroy_node(self):
            print(f'context ok at destroy: {rclpy.ok()}', flush=True)
            super().destroy_node()

    run_nodes([Stops], ['x'])
''')


def test_a_signal_ends_the_spin_with_the_context_up_for_the_last_flush(domain_id,
                                                                        tmp_path):
    """SIGINT and SIGTERM stop the spin, and the nodes are destroyed (their publishers
    waiting for acknowledgements) before the context shuts down: with rclpy's own
    handler the context was down first and no writer could flush."""
    script = tmp_path / 'stopping.py'
    script.write_text(STOPPING_NODE)
    for sig in (signal.SIGINT, signal.SIGTERM):
        proc = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True,
                                env=graph_env(domain_id))
        try:
            assert proc.stdout.readline().strip() == 'spinning'
            proc.send_signal(sig)
            out, _ = proc.communicate(timeout=30)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        assert proc.returncode == 0, out
        assert 'context ok at destroy: True' in out, out
        assert 'published: /x=0' in out and 'could not wait' not in out, out


def test_process_priority_raises_every_thread_for_the_block_only():
    """The runner's program is the control path for a while only: every thread at
    SCHED_FIFO inside the block (one started before it too), as it was after."""
    quiet = types.SimpleNamespace(info=lambda *_: None, warning=lambda *_: None)
    node = types.SimpleNamespace(get_logger=lambda: quiet)
    done = threading.Event()
    worker = threading.Thread(target=done.wait)
    worker.start()
    before = os.sched_getscheduler(0), os.sched_getscheduler(worker.native_id)
    try:
        with process_priority(node, 3) as raised:
            if not raised:
                pytest.skip('this process may not take SCHED_FIFO')
            assert os.sched_getscheduler(0) == os.SCHED_FIFO
            assert os.sched_getparam(worker.native_id).sched_priority >= 3
        assert (os.sched_getscheduler(0), os.sched_getscheduler(worker.native_id)) == before
    finally:
        done.set()
        worker.join()


def test_stop_signals_note_the_first_and_hand_on_the_second():
    seconds = []
    before = signal.getsignal(signal.SIGINT)     # an xdist worker ignores SIGINT
    stop = StopSignals(on_second=seconds.append).install()
    try:
        assert not stop
        os.kill(os.getpid(), signal.SIGTERM)
        assert stop.requested == 'SIGTERM' and seconds == []
        os.kill(os.getpid(), signal.SIGINT)
        assert seconds == [signal.SIGINT]
    finally:
        stop.restore()
    assert signal.getsignal(signal.SIGINT) is before


class FakeProcess:
    def __init__(self, nodes, pid):
        self.nodes, self.pid, self.dead = tuple(nodes), pid, False
        self.popen = type('P', (), {'returncode': None})()

    @property
    def name(self):
        return '+'.join(self.nodes)

    def alive(self):
        return not self.dead


class FakeGraph:
    def __init__(self):
        self.nodes = [FakeProcess(['plant'], 1), FakeProcess(['controller'], 2)]

    def dead(self):
        latest = {p.name: p for p in self.nodes}
        return [p for p in latest.values() if not p.alive()]

    def restart(self, name):
        old = next(p for p in reversed(self.nodes) if name in p.nodes)
        new = FakeProcess(old.nodes, old.pid + 10)
        self.nodes.append(new)
        return new


def test_supervisor_reports_once_and_respawns_after_the_delay():
    now = [0.0]
    graph = FakeGraph()
    quiet = Supervisor(graph, respawn=False, clock=lambda: now[0])
    graph.nodes[1].dead, graph.nodes[1].popen.returncode = True, -9
    events = quiet.poll()
    assert [e.kind for e in events] == ['exited'] and 'status -9' in events[0].text
    assert quiet.poll() == [] and quiet.deaths == 1                  # reported once
    graph = FakeGraph()
    sup = Supervisor(graph, respawn=True, respawn_delay_s=1.0, clock=lambda: now[0])
    graph.nodes[1].dead = True
    assert [e.kind for e in sup.poll()] == ['exited']
    now[0] = 0.5
    assert sup.poll() == []                                           # not yet
    now[0] = 1.0
    events = sup.poll()
    assert [e.kind for e in events] == ['respawned'] and events[0].process.pid == 12
    assert sup.poll() == [] and sup.respawns == 1


def test_supervisor_respawns_only_once_the_dead_process_has_left_the_graph():
    now, gone = [0.0], [False]
    graph = FakeGraph()
    asked = []

    def predecessor_gone(proc):
        asked.append(proc.pid)
        return gone[0]
    sup = Supervisor(graph, respawn=True, respawn_delay_s=1.0, clock=lambda: now[0],
                     predecessor_gone=predecessor_gone)
    graph.nodes[1].dead = True
    assert [e.kind for e in sup.poll()] == ['exited']
    now[0] = 2.5                                   # the delay has passed, its lease not
    assert sup.poll() == [] and asked == [2]
    gone[0] = True
    events = sup.poll()
    assert [e.kind for e in events] == ['respawned'] and events[0].process.pid == 12


def _start_up(args, log_dir, env):
    """`twolink up` with the controller alone in its process (the one the test kills) and
    the other nodes composed; (the process, pids by process label)."""
    proc = subprocess.Popen(['twolink', 'up', '--arrangement', alone(interfaces.CONTROLLER_NODE),
                             '--log-dir', str(log_dir), *args],
                            stderr=subprocess.PIPE, text=True, env=env)
    line = ''
    deadline = time.monotonic() + 90
    while 'running' not in line and time.monotonic() < deadline:
        line = proc.stderr.readline()
    pids = dict(x.split('=') for x in line.split('(')[1].split(')')[0].split(', '))
    return proc, {k: int(v) for k, v in pids.items()}


def _log_hosting(log_dir, node):
    """The log file of the process that hosts ``node`` (``a+b.log`` names its nodes)."""
    return next(p for p in log_dir.glob('*.log') if node in p.stem.split('+'))


def _wait_for(path, needle, timeout_s=30.0, count=1):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if os.path.exists(path) and open(path).read().count(needle) >= count:
            return True
        time.sleep(0.2)
    return False


@pytest.mark.wallclock                      # a 0.3 s lockstep watchdog
def test_a_dead_node_does_not_end_the_graph_and_respawn_brings_it_back(domain_id, tmp_path):
    """kill -9 of the controller: `twolink up` reports it, the bridge holds 0 V and the
    others run on to the end of the run; with --respawn a new controller takes over from
    a clean state."""
    env = graph_env(domain_id)
    children = []
    proc = None
    try:
        proc, pids = _start_up(['--duration', '3', '--set', 'timing.lockstep_timeout_s:=0.3'],
                               tmp_path / 'a', env)
        children += pids.values()
        # mid-run: `twolink up` says "running" when it sees the graph matched, and the
        # plant starts when its own gate sees the loop matched, a moment later; a
        # controller killed in between leaves a plant that waits for it (seen once)
        assert _wait_for(_log_hosting(tmp_path / 'a', interfaces.PLANT_NODE),
                         'starting the simulation'), \
            'the plant did not start'
        os.kill(pids['controller'], signal.SIGKILL)
        _, err = proc.communicate(timeout=120)
        assert proc.returncode == 0, err
        assert 'controller (pid' in err and 'exited with status -9' in err
        assert 'the other nodes keep running' in err and 'reached 3 s' in err
        assert 'output 0 V' in _log_hosting(tmp_path / 'a', interfaces.BRIDGE_NODE).read_text()
        proc, pids = _start_up(['--respawn', '--respawn-delay', '0.5'], tmp_path / 'b', env)
        children += pids.values()
        log = tmp_path / 'b' / 'controller.log'
        assert _wait_for(log, 'first control sample')
        os.kill(pids['controller'], signal.SIGKILL)
        assert _wait_for(log, 'first control sample', count=2), 'no respawned controller'
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=90)
        assert proc.returncode == 0 and 'controller respawned (pid' in err, err
    finally:
        if proc is not None and proc.poll() is None:
            proc.kill()
            proc.wait()
        for pid in children:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
