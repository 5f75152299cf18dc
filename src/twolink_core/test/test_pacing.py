"""The plant's and the bridge's state machines (twolink_core.timing.pacing), without ROS."""
from twolink_core.timing.pacing import CommandWatchdog
from twolink_core.timing.pacing import InputHold
from twolink_core.timing.pacing import LockstepStep
from twolink_core.timing.pacing import RealtimeClock
from twolink_core.timing.pacing import RecorderPacing
from twolink_core.timing.pacing import StartGate
from twolink_core.timing.pacing import missing_loop_ends
from twolink_core.timing.pacing import unmatched_writers


def test_start_gate_waits_for_request_and_settle():
    gate = StartGate(requested=False, settle_s=0.5)
    assert not gate.poll(True, 0.0)                       # not asked yet
    assert gate.request()
    assert not gate.poll(True, 1.0) and not gate.poll(True, 1.4)
    assert not gate.poll(False, 1.6)                      # matching lost: settle again
    assert not gate.poll(True, 2.0) and gate.poll(True, 2.6)
    assert gate.started and not gate.poll(True, 3.0) and not gate.request()


def test_lockstep_step_needs_every_joint_and_times_out():
    step = LockstepStep()
    assert not step.arrived(0)                            # no step waiting: ignored
    step.begin(10.0)
    assert not step.arrived(1) and step.missing() == [0]
    assert not step.overdue(13.9, 4.0) and step.overdue(14.1, 4.0)
    assert step.arrived(0)
    step.done(10.5)
    assert not step.waiting and step.steps == 1 and step.longest_wait_s == 0.5
    step.begin(11.0)
    step.done()                                           # not taken (stopped): not counted
    assert step.steps == 1


def test_recorder_pacing_holds_then_ignores_a_stalled_recorder():
    pacing = RecorderPacing(max_lag_ns=200, timeout_s=2.0)
    assert not pacing.behind(10_000)                      # no recorder reports: free
    pacing.progress(1000)
    assert not pacing.behind(1200) and pacing.behind(1201)
    pacing.hold(5.0)
    pacing.hold(6.0)                                      # already held: keeps 5.0
    assert pacing.held and not pacing.stalled(6.9) and pacing.stalled(7.1)
    assert pacing.ignored and not pacing.held and not pacing.behind(10 ** 9)
    assert pacing.progress(5000) and not pacing.ignored   # back: pacing again
    pacing.gone()
    assert not pacing.behind(10 ** 9)


def test_realtime_clock_rounds_due_steps_and_drops_beyond_the_catch_up():
    clock = RealtimeClock(origin=0.0, period_s=0.001, max_catch_up=20)
    assert clock.due(0, 0.00097) == 1                     # a tick a little early
    assert clock.due(1, 0.00203) == 1
    clock.taken(2, 0.0041)                                # 2.1 ms late
    assert clock.stats.late == 1 and abs(clock.stats.max_lateness_s - 0.0021) < 1e-12
    assert clock.due(2, 0.1) == 20 and clock.stats.dropped == 78
    assert clock.due(22, 0.1) == 0                        # the origin moved on


def test_input_hold_zeroes_stale_nonzero_voltages():
    hold = InputHold(0.25)
    assert hold.expired(10.0, [3.0, 0.0]) == []           # nothing received yet
    hold.received(0, 1.0)
    hold.received(1, 1.0)
    assert hold.expired(1.2, [3.0, 1.0]) == [] and hold.expired(1.3, [3.0, 0.0]) == [0]


def test_command_watchdog_lockstep_and_realtime():
    dog = CommandWatchdog(lockstep=True, timeout_s=2.0)
    assert dog.command(0, 0.0) == 'unsolicited'
    assert dog.control_step(1.0) == []
    assert dog.command(0, 1.1) == 'first' and dog.check(3.1) == [1]
    assert dog.control_step(4.0) == [1]                   # tripped: answered at once
    assert dog.command(1, 4.1) == 'resumed'
    assert dog.check(6.2) == [0]                          # joint 0 trips again
    dog.reset()                                           # the plant restarted
    assert dog.control_step(7.0) == [] and dog.command(0, 7.1) == 'first'
    assert dog.control_step(8.0) == [] and dog.command(0, 8.1) == 'forward'
    rt = CommandWatchdog(lockstep=False, timeout_s=0.25)
    assert rt.check(100.0) == []                          # not armed before a command
    assert rt.command(0, 1.0) == 'first' and rt.check(1.2) == [] and rt.check(1.3) == [0]
    assert rt.check(1.4) == [] and rt.command(0, 1.5) == 'resumed'
    assert rt.command(0, 1.6) == 'forward'
    rt.reset()
    assert rt.check(100.0) == []                          # disarmed until a command


def test_unmatched_writers_names_each_writer_short_of_the_known_readers():
    reported = {'plant': {'writers': {'/arm/joint_states': 2, '/clock': 3}},
                'controller': {'writers': {'/arm/controller/terms': 0}}}
    readers = {'/arm/joint_states': 3, '/clock': 3}
    assert unmatched_writers(reported, readers) == ['plant: /arm/joint_states (2/3)']
    readers['/arm/controller/terms'] = 1
    assert unmatched_writers(reported, readers) == [
        'controller: /arm/controller/terms (0/1)', 'plant: /arm/joint_states (2/3)']
    readers['/arm/joint_states'] = 2
    reported['controller']['writers']['/arm/controller/terms'] = 1
    assert unmatched_writers(reported, readers) == []


def test_unmatched_writers_names_each_reader_short_of_the_known_writers():
    reported = {'controller': {'writers': {}, 'readers': {'/arm/reference': 0,
                                                          '/arm/encoder/joint_states': 1}}}
    writers = {'/arm/reference': 1, '/arm/encoder/joint_states': 1}
    assert unmatched_writers(reported, {}, writers) == [
        'controller: reads /arm/reference (0/1)']
    reported['controller']['readers']['/arm/reference'] = 1
    assert unmatched_writers(reported, {}, writers) == []


def test_missing_loop_ends_names_each_wire_end_the_graph_lacks():
    from twolink_core import interfaces as i
    loop = i.LOOP_NODES
    # the recorder reads the reference, so the topic "has both ends" without the
    # controller's reader: the race this check closes
    ends = {t: ({w}, set(r) | {i.RECORDER_NODE}) for t, (w, r) in i.LOOP_WIRING.items()}
    assert missing_loop_ends(i.LOOP_WIRING, loop, ends) == []
    ends[i.REFERENCE] = ({i.TRAJECTORY_NODE}, {i.RECORDER_NODE})
    del ends[i.PWM[1]]
    assert missing_loop_ends(i.LOOP_WIRING, loop, ends) == [
        f'{i.REFERENCE}: read by {i.CONTROLLER_NODE}',
        f'{i.PWM[1]}: written by {i.CONTROLLER_NODE}', f'{i.PWM[1]}: read by {i.BRIDGE_NODE}']
    # a test standing in for the controller: its wires are the test's own
    without = [n for n in loop if n != i.CONTROLLER_NODE]
    assert missing_loop_ends(i.LOOP_WIRING, without, ends) == []


def test_tripped_pace_answers_once_a_period_and_hands_owed_steps_to_commands():
    from twolink_core.timing.pacing import TrippedPace
    pace = TrippedPace(0.001)
    assert pace.request([0, 1], 10.0) == [0, 1]
    assert pace.request([0, 1], 10.0002) == [] and pace.owed == [0, 1]
    assert pace.due(10.0005) == []                        # not yet
    assert pace.take(1) and pace.owed == [0]              # a command came in time
    assert pace.due(10.001) == [0] and pace.owed == []
    assert pace.request([0], 10.0015) == [] and pace.due(10.002) == [0]
    pace.clear()
    assert pace.request([1], 10.0021) == [1]
