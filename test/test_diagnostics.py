"""/diagnostics on every node (diagnostic_msgs/DiagnosticArray, about 1 Hz): OK in a
healthy run; a fault turns the right entry to ERROR or WARN, and it comes back."""
import signal
import time

from diagnostic_msgs.msg import DiagnosticArray
from diagnostic_msgs.msg import DiagnosticStatus
import pytest

from graph_helpers import alone
from twolink_core import interfaces

pytestmark = pytest.mark.ros
OK, WARN, ERROR = (int.from_bytes(x, 'little') for x in
                   (DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR))


def latest(rec, since_ns=0):
    """The newest status of every name received after ``since_ns`` (probe time)."""
    out = {}
    for t, msg in zip(rec.received_ns, rec.messages):
        if t >= since_ns:
            for st in msg.status:
                out[st.name] = st
    return out


def level(st):
    return int.from_bytes(st.level, 'little') if isinstance(st.level, bytes) else st.level


def wait_for(session, rec, predicate, timeout_s, what):
    def check():
        return predicate(latest(rec, session_mark[0]))
    session_mark = [time.monotonic_ns()]
    try:
        session.spin_until(check, timeout_s, what, allow_dead=True)
    except TimeoutError as err:
        last = latest(rec, session_mark[0])
        raise TimeoutError(f'{err}; last seen: ' + '; '.join(
            f'{name} level {level(st)}: {st.message}' for name, st in sorted(last.items()))
        ) from None
    return latest(rec, session_mark[0])


@pytest.mark.wallclock                      # a 0.3 s lockstep watchdog
@pytest.mark.timeout(180)
def test_every_node_reports_and_a_controller_kill_is_an_error_until_it_is_back(
        make_session, tmp_path):
    session = make_session(overrides=['timing.lockstep_timeout_s:=0.3',
                                      'timing.realtime_priority:=0'],
                           arrangement=alone(interfaces.CONTROLLER_NODE),
                           record_to=str(tmp_path / 'bag'))
    diag = session.record('/diagnostics', DiagnosticArray)
    session.start()
    nodes = (*interfaces.LOOP_NODES, interfaces.RECORDER_NODE)
    names = [f'{n}: {task}' for n in nodes for task in ('problems', 'output')]
    seen = wait_for(session, diag, lambda s: all(n in s for n in names), 30,
                    'diagnostics from every node')
    for name in names:
        assert level(seen[name]) == OK, (name, seen[name].message)

    def plant_rates(statuses):
        return {kv.key: float(kv.value) for kv in statuses['plant: output'].values
                if kv.key.endswith('[msg/s]')} if 'plant: output' in statuses else {}
    running = wait_for(session, diag, lambda s: any(r > 100 for r in plant_rates(s).values()),
                       30, 'the plant to report its publishing rate')
    assert plant_rates(running)['/twolink/joint_states [msg/s]'] > 100
    # kill -9 of the controller: the bridge's watchdog holds 0 V -> ERROR
    session.graph.kill(interfaces.CONTROLLER_NODE, signal.SIGKILL)
    bad = wait_for(session, diag, lambda s: level(s.get('driver_bridge: output',
                                                        seen[names[0]])) == ERROR, 20,
                   'the bridge to report its watchdog')
    assert 'watchdog' in bad['driver_bridge: output'].message
    problems = wait_for(session, diag, lambda s: 'driver_bridge: problems' in s and
                        level(s['driver_bridge: problems']) == ERROR, 10, 'bridge problems')
    assert 'no command on' in problems['driver_bridge: problems'].message
    # a new controller: back to OK
    session.restart(interfaces.CONTROLLER_NODE)
    try:
        wait_for(session, diag, lambda s: all(level(s.get(f'{n}: {t}', bad[
            'driver_bridge: output'])) == OK for n in (interfaces.BRIDGE_NODE,
                                                       interfaces.CONTROLLER_NODE)
            for t in ('problems', 'output')), 60, 'OK again after the restart')
    except TimeoutError as err:
        # an open failure (a restarted controller that never got a reference): which
        # writers count which readers tells a discovery fault from a delivery fault
        raise TimeoutError(f'{err}; writers matched: {writer_matches(session)}') from None


def writer_matches(session):
    """Each loop node's writers and readers and what they have matched (its
    ``~/matched_subscriptions`` answer), and the probe's subscriber counts."""
    from std_srvs.srv import Trigger
    out = {}
    for node in (interfaces.TRAJECTORY_NODE, interfaces.BRIDGE_NODE,
                 interfaces.CONTROLLER_NODE):
        try:
            out[node] = session.call(Trigger, f'{node}/matched_subscriptions',
                                     Trigger.Request(), 10).message
        except (TimeoutError, RuntimeError) as err:          # no answer, a node died
            out[node] = str(err)
    out['probe'] = {t: session.probe.count_subscribers(session.topic(t))
                    for t in (interfaces.REFERENCE, interfaces.ENCODER_STATES)}
    return out
