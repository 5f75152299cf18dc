"""The four-process graph in lockstep: set point, determinism, equality with offline."""
import numpy as np
import pytest
from sensor_msgs.msg import JointState

from graph_helpers import joint_state_arrays
from graph_helpers import offline
from graph_helpers import steady_error_deg
from twolink_core import interfaces
from twolink_core.control.trajectory import TrajectoryConfig

pytestmark = pytest.mark.ros

TARGET = (TrajectoryConfig().joint1.target_rad, TrajectoryConfig().joint2.target_rad)


def run_graph(make_session, seconds, overrides=()):
    session = make_session(overrides=list(overrides))
    states = session.record(interfaces.JOINT_STATES, JointState)
    session.start()
    session.run_until_sim_time(seconds, timeout_s=120)
    session.close()                     # the plant stops first, so nothing is in flight
    stamps, pos, vel = joint_state_arrays(states.messages)
    return stamps, pos, vel


SHARED = pytest.mark.xdist_group('default_lockstep_run')     # conftest.default_lockstep_run


@SHARED
def test_lockstep_is_deterministic_and_equals_offline_simulation(make_session,
                                                                  default_lockstep_run):
    """Two runs give identical data, and both equal the offline loop of the same core
    (the first is the shared 5 s default run, compared over the second's 1.5 s)."""
    a = default_lockstep_run
    b = run_graph(make_session, 1.5)
    n = min(len(a[0]), len(b[0]))
    assert n >= 1500
    assert np.array_equal(a[0][:n], np.arange(n) * 1_000_000)      # every step, in order
    assert np.array_equal(a[1][:n], b[1][:n]) and np.array_equal(a[2][:n], b[2][:n])
    ref = offline(n / 1000.0)
    assert np.max(np.abs(a[1][:n] - ref.position[:n])) <= 1e-9
    assert np.max(np.abs(a[2][:n] - ref.velocity[:n])) <= 1e-9


OVERRIDES = ('trajectory.kind:=sinusoid', 'controller.mode:=pid_friction_feedforward',
             'timing.control_rate_hz:=500.0', 'robot.arm.payload_mass_kg:=0.1',
             'controller.joint1.p:=40.0',
             # a feedforward model given as base parameters (as an inertia identification
             # writes them): 1.1 x the nominal arm's
             'controller.model_base_parameters:=[0.046392, 0.006127, 0.003629, 0.012429, '
             '1.378728, 0.231102]')


def test_graph_equals_the_batch_simulator_on_the_same_settings(make_session):
    """`twolink simulate`'s compiled loop, fed the graph's overrides, is the graph's run."""
    from twolink_core.parameter_file import build_scenario
    from twolink_core.sim.batch import simulate_batch
    stamps, pos, _ = run_graph(make_session, 1.2, OVERRIDES)
    n = len(stamps)
    assert n >= 1200
    scenario = build_scenario(None, list(OVERRIDES), n / 1000.0)
    assert scenario.controller.mode == 'pid_friction_feedforward'
    assert scenario.controller.model_base_parameters[0] == 0.046392
    batch = simulate_batch([scenario])
    assert np.max(np.abs(pos - batch.position[0, :n])) <= 1e-9


@SHARED
def test_setpoint_60_degrees_reached_on_both_joints(default_lockstep_run):
    """The default controller (PID + friction compensation) settles within 0.2 deg.

    0.2 deg is under four encoder counts (6533 counts/rev: 0.055 deg each): the encoder
    quantises what the controller sees, and static friction holds the arm wherever the
    remaining torque falls below breakaway, so zero error is not physical.
    """
    stamps, pos, _ = default_lockstep_run
    err = steady_error_deg(stamps, pos, TARGET)
    assert np.all(err < 0.2), err


def test_analyze_computes_the_batch_metrics_of_the_same_run(make_session, tmp_path):
    """One definition of the tracking figures: `twolink analyze` on a recorded graph run
    gives exactly (bit for bit) the batch simulator's RMSE, maximum error and PWM
    saturation share for the same settings. No reader outside the graph's process (its
    end is the plant's plant/idle): the recorder gets every loop message handed over in
    the process, none from DDS."""
    from twolink_analysis.analysis import analyze
    from twolink_core.parameter_file import build_scenario
    from twolink_core.sim.batch import simulate_batch
    overrides = ['trajectory.kind:=sinusoid', 'controller.mode:=pid']
    session = make_session(overrides=overrides + ['plant.stop_after_s:=1.5'],
                           record_to=str(tmp_path / 'bag'))
    session.start()
    session.run_until_sim_time(1.5, timeout_s=120, clock_topic=None, idle_ends=True)
    session.settle_last_step()
    session.close()
    result = analyze(str(tmp_path / 'bag'), str(tmp_path / 'analysis'))
    n = len(result.signals.time)
    batch = simulate_batch([build_scenario(None, overrides, n / 1000.0)])
    for j, joint in enumerate(interfaces.JOINT_NAMES):
        m = result.metrics[joint]
        assert m['rmse_deg'] == np.degrees(batch.rmse_rad[0, j])
        assert m['max_error_deg'] == np.degrees(batch.max_error_rad[0, j])
        assert m['pwm_saturated_share'] == batch.saturation_fraction[0, j]
    assert batch.saturation_fraction[0, 0] > 0.05          # the figure is not trivially 0
