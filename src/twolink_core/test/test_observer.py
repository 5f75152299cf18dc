"""The momentum observer (twolink_core.control.observer): exact on exact signals, what it
estimates of a push in the offline loop while the arm moves, blind to it at rest, and
refused where it cannot run."""
import numpy as np
import pytest

from twolink_core.control.controller import ControllerConfig
from twolink_core.control.controller import model_row
from twolink_core.control.observer import MomentumObserver
from twolink_core.control.observer import tip_force_estimate
from twolink_core.errors import ParameterError
from twolink_core.model.params import RobotParams
from twolink_core.model.plant import Plant
from twolink_core.model.tip_load import TipWrench
from twolink_core.model.tip_load import tip_joint_torques
from twolink_core.parameter_file import build_scenario
from twolink_core.sim.simulation import simulate

ROBOT = RobotParams()
L1, L2 = ROBOT.arm.link1_length_m, ROBOT.arm.link2_length_m


def test_the_residual_follows_an_external_torque_with_its_bandwidth():
    """A frictionless arm swinging under 1 V with 2 N along -y at the tip, the observer
    fed its exact angles (a two-sample window) with the exact model: the residual is the
    push's J^T F through the first-order lag dr/dt = K (tau_ext - r) that defines it,
    within 1 % of the torque, from its first sample on."""
    robot = ROBOT.replace(friction=ROBOT.friction.replace(model='none'))
    dt, gain = 1e-4, 50.0
    plant = Plant(robot, dt, 1, (-1.0, 0.9))
    zero = ((0.0, 0.0, 0.0, 1.0) * 2,) * 2                   # eq. (42) with no friction
    obs = MomentumObserver(gain, model_row(ControllerConfig(), robot), zero, window=2)
    push = TipWrench(0.0, -2.0)
    history, lagged, worst = [], np.zeros(2), 0.0
    for _ in range(int(0.2 / dt)):
        q = plant.position
        tau = np.array(tip_joint_torques(*q, L1, L2, push))
        history.append(tau)
        est = obs.update(q, (1.0, 1.0), dt)
        if obs.ready:
            at = history[-1 - obs.delay_samples]
            worst = max(worst, float(np.abs(np.array(est) - lagged).max()))
            lagged = lagged + gain * dt * (at - lagged)
        plant.step(1.0, 1.0, external_nm=tuple(tau))
    assert worst < 0.01 * float(np.abs(history).max()), worst


def estimates(kind):
    """The offline loop with the observer at 50/s and a 1 N push down at the tip from 2 s
    for 2 s: per control sample, the tip force estimate and the push at the sample it is
    at (40 samples back), and whether the arm stood still there."""
    scenario = build_scenario(None, [
        f'trajectory.kind:={kind}', 'controller.observer_gain_per_s:=50.0',
        'plant.push_force_n:=[0.0, -1.0]', 'plant.push_start_s:=2.0',
        'plant.push_duration_s:=2.0'], 4.0)
    res = simulate(scenario)
    delay = 40
    out = []
    for k in range(delay, len(res.time)):
        at = k - delay
        force = tip_force_estimate(*res.encoder_position[at], L1, L2,
                                   res.parts['external_torque'][k])
        pushing = 2.0 <= res.time[at] < 4.0
        if force is not None and res.time[at] >= 1.0:
            out.append((res.time[at], *force, -1.0 if pushing else 0.0,
                        np.abs(res.velocity[at]).max() < 1e-9))
    return np.array(out)


def test_a_push_on_a_moving_arm_is_estimated_and_one_at_rest_is_not():
    """Moving (the 0.5 Hz sinusoid): the tip force within 0.15 N of the push as a median
    while it acts (measured 0.10 N; 0.07 N without a push; the largest errors at the
    reversals, where the joints stick). Standing at the set point: static friction holds
    whatever is within Fs and the model's friction there is nought, so the estimate is
    the push plus that friction: off by more than the push (measured 0.9 N)."""
    moving = estimates('sinusoid')
    during = moving[(moving[:, 0] >= 2.1) & (moving[:, 0] < 4.0)]
    err = np.hypot(during[:, 1], during[:, 2] - during[:, 3])
    assert np.median(err) < 0.15, np.median(err)
    standing = estimates('step')
    held = standing[(standing[:, 0] >= 2.1) & (standing[:, 0] < 4.0) & (standing[:, 4] == 1)]
    err = np.hypot(held[:, 1], held[:, 2] - held[:, 3])
    assert len(held) > 1000 and np.median(err) > 0.5


def test_the_observer_runs_only_where_the_host_closes_the_loop():
    with pytest.raises(ParameterError, match='observer_gain_per_s'):
        ControllerConfig(observer_gain_per_s=50.0, location='device')
    assert tip_force_estimate(0.3, 0.0, L1, L2, (0.1, 0.1)) is None       # straight arm
