"""Trajectories (step, sinusoid, Fig. 6-8 quintics) and the offline closed loop."""
import subprocess
import sys

import numpy as np
import pytest

from twolink_core.control.controller import ControllerConfig
from twolink_core.control.trajectory import PAPER_MOVES_DEG
from twolink_core.control.trajectory import JointTrajectoryConfig
from twolink_core.control.trajectory import Trajectory
from twolink_core.control.trajectory import TrajectoryConfig
from twolink_core.control.trajectory import paper_move
from twolink_core.errors import ParameterError
from twolink_core.sim.simulation import Scenario
from twolink_core.sim.simulation import simulate


def numeric_derivative(f, t, h=1e-6):
    return (np.array(f(t + h)) - np.array(f(t - h))) / (2 * h)


@pytest.mark.parametrize('config', [
    TrajectoryConfig(kind='sinusoid'),
    TrajectoryConfig(kind='sinusoid', joint2=JointTrajectoryConfig(
        amplitude_rad=0.3, frequency_hz=1.3, offset_rad=0.1, phase_rad=0.7)),
    paper_move('fig7'),
])
def test_velocity_and_acceleration_are_derivatives(config):
    traj = Trajectory(config)
    for t in (0.13, 0.77, 1.41):
        s = traj.sample(t)
        assert np.allclose(s.velocity, numeric_derivative(
            lambda x: traj.sample(x).position, t), atol=1e-6)
        assert np.allclose(s.acceleration, numeric_derivative(
            lambda x: traj.sample(x).velocity, t), atol=1e-5)


def test_step_default_is_the_paper_60_degree_set_point():
    traj = Trajectory(TrajectoryConfig(kind='step', start_time_s=0.5))
    before, after = traj.sample(0.49), traj.sample(0.5)
    assert np.allclose(np.degrees(after.position) - np.degrees(before.position), 60.0)
    assert after.velocity == (0.0, 0.0)


def test_sinusoid_is_half_hertz():
    traj = Trajectory(TrajectoryConfig(kind='sinusoid'))
    assert np.allclose(traj.sample(0.0).position, traj.sample(2.0).position)
    assert np.allclose(traj.sample(0.0).velocity, 0.0)


@pytest.mark.parametrize('name', sorted(PAPER_MOVES_DEG))
def test_paper_moves_are_rest_to_rest_quintics(name):
    config = paper_move(name)
    traj = Trajectory(config)
    a1, b1, a2, b2 = PAPER_MOVES_DEG[name]
    start, end = traj.sample(0.0), traj.sample(config.duration_s)
    assert np.allclose(np.degrees(start.position), (a1, a2))
    assert np.allclose(np.degrees(end.position), (b1, b2))
    for s in (start, end):
        assert np.allclose(s.velocity, 0.0) and np.allclose(s.acceleration, 0.0)
    with pytest.raises(ParameterError, match='move'):
        paper_move('fig9')


def steady_error_deg(result, seconds=1.0):
    n = int(seconds / (result.time[1] - result.time[0]))
    return np.degrees(np.abs(result.reference_position[-n:] - result.position[-n:])).mean(0)


def test_offline_setpoint_reached_and_compensator_beats_pid():
    base = Scenario(duration_s=5.0)
    pid = simulate(base.replace(controller=ControllerConfig(mode='pid')))
    comp = simulate(base.replace(controller=ControllerConfig(mode='pid_friction')))
    err_pid, err_comp = steady_error_deg(pid), steady_error_deg(comp)
    assert np.all(err_comp < 0.2), err_comp           # 0.055 deg is one encoder count
    assert np.all(err_comp < err_pid), (err_comp, err_pid)


def test_offline_simulation_is_deterministic():
    a = simulate(Scenario(duration_s=0.5))
    b = simulate(Scenario(duration_s=0.5))
    assert np.array_equal(a.position, b.position) and np.array_equal(a.pwm, b.pwm)


def test_core_imports_no_rclpy():
    code = ("import sys; sys.modules['rclpy'] = None\n"
            "import importlib, pkgutil, twolink_core\n"
            "for m in pkgutil.walk_packages(twolink_core.__path__, 'twolink_core.'):\n"
            "    importlib.import_module(m.name)\n"
            "assert not any(k.startswith(('rclpy', 'rosidl')) for k in sys.modules"
            " if sys.modules[k] is not None)\n")
    subprocess.run([sys.executable, '-c', code], check=True)
