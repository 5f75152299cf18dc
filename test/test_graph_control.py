"""Controller behaviour over topics: runtime parameter changes, compensation vs PID."""
import math

import numpy as np
import pytest
from sensor_msgs.msg import JointState

from graph_helpers import get_parameters
from graph_helpers import joint_state_arrays
from graph_helpers import logs_of
from graph_helpers import set_parameters
from graph_helpers import steady_error_deg
from graph_helpers import wait_for_log
from twolink_core import interfaces
from twolink_core.control.trajectory import TrajectoryConfig

pytestmark = pytest.mark.ros

TARGET = (TrajectoryConfig().joint1.target_rad, TrajectoryConfig().joint2.target_rad)
CTRL = interfaces.CONTROLLER_NODE


def settle(make_session, mode, seconds=5.0):
    session = make_session(overrides=[f'controller.mode:={mode}'])
    states = session.record(interfaces.JOINT_STATES, JointState)
    session.start()
    session.run_until_sim_time(seconds, timeout_s=120)
    session.close()
    stamps, pos, _ = joint_state_arrays(states.messages)
    return steady_error_deg(stamps, pos, TARGET)


@pytest.mark.xdist_group('default_lockstep_run')      # conftest.default_lockstep_run
def test_friction_compensation_leaves_less_steady_state_error_than_pid(make_session,
                                                                        default_lockstep_run):
    """Same settings, two runs: PID alone vs PID + friction compensation (the paper's
    claim; the default controller's run is the shared 5 s one). Measured here: PID 0.81 /
    0.12 deg, with compensation 0.10 / 0.07 deg."""
    from conftest import DEFAULT_RUN_S
    err_pid = settle(make_session, 'pid', DEFAULT_RUN_S)
    stamps, pos, _ = default_lockstep_run
    err_comp = steady_error_deg(stamps, pos, TARGET)
    assert np.all(err_comp < err_pid), (err_comp, err_pid)


def offline_with_switch(n_steps, switch_step, before, after):
    """Offline positions of the default scenario, controller ``before`` until the control
    step ``switch_step``, ``after`` from it on (what a parameter change does in the graph)."""
    from twolink_core.parameter_file import load_scenario
    from twolink_core.sim.simulation import LoopStep
    scenario = load_scenario(duration_s=n_steps / 1000.0)
    loop = LoopStep(scenario.replace(controller=before))
    position = np.zeros((n_steps, 2))
    for k in range(n_steps):
        if k == switch_step:
            loop.controller.set_config(after)
        position[k] = loop.plant.position
        loop.advance()
    return position


def test_runtime_mode_switch_and_refused_values(make_session):
    """Invalid values are refused with a reason and change nothing; then 5 s under PID
    alone, and the running controller switched to PID + friction compensation through the
    parameter service: joint 1's error shrinks at once, and the run equals the offline
    simulation switched at the same control step."""
    from twolink_core.control.controller import ControllerConfig
    session = make_session(overrides=['controller.mode:=pid'])
    states = session.record(interfaces.JOINT_STATES, JointState)
    # the refusals while the plant waits at t = 0 (the controller's parameter service is
    # the same before and during the run): during the run, a lockstep loop that nothing
    # holds ran on for 26 s of calls beside a busy core, and the 1 kHz probe fell behind
    # and lost a quarter of its samples
    session.start(start_simulation=False)
    for bad, needle in (({'controller.joint1.p': -1.0}, 'controller.joint1.p'),
                        ({'controller.mode': 'magic'}, 'controller.mode'),
                        ({'controller.joint2.i': math.nan}, 'controller.joint2.i'),
                        ({'controller.joint1.u_clamp_min': 20.0}, 'u_clamp_min'),
                        ({'controller.joint1.d': 'soft'}, 'must be a number'),
                        ({'robot.arm.link1_length_m': 0.3}, 'read-only')):
        result = set_parameters(session, CTRL, bad)[0]
        assert not result.successful and needle in result.reason, (bad, result.reason)
    assert get_parameters(session, CTRL, ['controller.mode', 'controller.joint1.p']) == \
        ['pid', pytest.approx(10 * 12 / 255 * 180 / math.pi)]
    session.start_simulation()
    session.run_until_sim_time(5.0, timeout_s=120)
    stamps, pos, _ = joint_state_arrays(states.messages)
    err_pid = steady_error_deg(stamps, pos, TARGET)

    assert set_parameters(session, CTRL, {'controller.mode': 'pid_friction'})[0].successful
    # the controller says at which control sample the change took effect (the probe's
    # latest stamp would not: it can lag the loop by seconds under load; nor would counting
    # the terms it received: beside a busy core it loses some of the 1 kHz stream, which
    # nothing paces on it)
    needle = 'in force from the control sample at '
    wait_for_log(session, lambda: logs_of(session, CTRL), needle)
    line = next(x for x in logs_of(session, CTRL).splitlines() if needle in x)
    switch_step = int(line.split(needle)[1].split()[0]) // 1_000_000
    session.run_until_sim_time(switch_step / 1000.0 + 3.0, timeout_s=120)
    session.close()             # nothing runs on while the checks compute the offline run
    stamps, pos, _ = joint_state_arrays(states.messages)
    err_comp = steady_error_deg(stamps, pos, TARGET)
    assert err_comp[0] < 0.5 * err_pid[0], (err_comp, err_pid, switch_step)

    assert switch_step >= 5000
    # every sample the probe received equals the offline run at its step (a probe that
    # nothing paces can miss some under load: seen, 287 in a row, and 3,256 of 28,070
    # beside a busy core once the loop ran 2-4 x real time; each one it has counts). How
    # many it got is a figure; the comparison needs samples on both sides of the switch
    steps = stamps // 1_000_000
    assert np.array_equal(steps * 1_000_000, stamps) and np.all(np.diff(steps) > 0)
    print(f'FIGURE mode_switch_probe_samples={len(steps)} of {steps[-1] + 1}')
    assert (steps < switch_step).sum() > 1000 and (steps >= switch_step).sum() > 1000
    reference = offline_with_switch(int(steps[-1]) + 1, switch_step,
                                    ControllerConfig(mode='pid'),
                                    ControllerConfig(mode='pid_friction'))
    assert np.max(np.abs(pos - reference[steps])) <= 1e-9


def test_runtime_gain_change_takes_effect(make_session):
    """After setting joint 2's Kp mid-run, every published P term is Kp_new * error."""
    from std_msgs.msg import Float64MultiArray
    session = make_session()
    terms = session.record(interfaces.CONTROLLER_TERMS, Float64MultiArray)
    session.record(interfaces.JOINT_STATES, JointState)
    session.start()
    session.run_until_sim_time(0.5, timeout_s=60)
    new_kp = 123.0
    old_kp = get_parameters(session, CTRL, ['controller.joint2.p'])[0]
    assert set_parameters(session, CTRL, {'controller.joint2.p': new_kp})[0].successful
    rows = interfaces.CONTROLLER_TERM_NAMES

    error_row, p_row = 2 * rows.index('error') + 1, 2 * rows.index('p') + 1

    def error_and_p_terms():
        messages = terms.messages
        return (np.array([m.data[error_row] for m in messages]),
                np.array([m.data[p_row] for m in messages]))

    def new_gain_mask():
        error, p_term = error_and_p_terms()
        return np.isclose(p_term, new_kp * error, rtol=1e-12, atol=0) & (np.abs(error) > 1e-9)

    # the probe lags the loop (the terms come from another writer than the states, seconds
    # behind under load), so neither its count nor its latest stamp at the reply marks the
    # change: the first P term computed with the new gain does; every one before it is the
    # old gain's, every one from it on the new gain's. Wait until 200 of them have arrived.
    # (asked after every probe callback: cheap, it looks at the newest message only)
    first_new = [None]

    def enough_new_terms():
        messages = terms.messages
        if first_new[0] is None:
            if not messages:
                return False
            data = messages[-1].data
            if abs(data[error_row]) > 1e-9 and \
                    math.isclose(data[p_row], new_kp * data[error_row], rel_tol=1e-12):
                first_new[0] = len(messages)
            return False
        return len(messages) - first_new[0] > 200
    session.spin_until(enough_new_terms, 60, '200 P terms computed with the new gain')
    error, p_term = error_and_p_terms()
    new = new_gain_mask()
    switch = int(np.argmax(new))
    after, before = slice(switch, None), slice(0, switch)
    assert len(error[after]) > 100 and np.any(np.abs(error[after]) > 1e-3)
    assert np.allclose(p_term[after], new_kp * error[after], rtol=1e-12, atol=0)
    assert np.allclose(p_term[before], old_kp * error[before], rtol=1e-12, atol=0)
