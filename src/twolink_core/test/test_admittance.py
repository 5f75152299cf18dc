"""Admittance at the tip (twolink_core.control.admittance): the virtual mass-spring-damper
on its own, its standstill rule, its refusals, and the offline loop yielding to a push
the momentum observer estimates (the issue's aims, measured on the default arm)."""
import math

import numpy as np
import pytest

from twolink_core.control.admittance import ADMITTANCE_STANDSTILL_BAND_RAD as STANDSTILL_BAND_RAD
from twolink_core.control.admittance import MAX_POLE_DELAY_RAD
from twolink_core.control.admittance import Admittance
from twolink_core.control.admittance import AdmittanceConfig
from twolink_core.control.admittance import AxisAdmittance
from twolink_core.control.admittance import simulated_push_response
from twolink_core.control.controller import ControllerConfig
from twolink_core.control.observer import tip_force_estimate as tip_force
from twolink_core.errors import ParameterError
from twolink_core.model.kinematics import forward
from twolink_core.model.kinematics import jacobian
from twolink_core.model.params import RobotParams
from twolink_core.parameter_file import build_scenario
from twolink_core.sim.batch import compatible
from twolink_core.sim.batch import simulate_batch
from twolink_core.sim.simulation import simulate

ROBOT = RobotParams()
LINKS = (ROBOT.arm.link1_length_m, ROBOT.arm.link2_length_m)
#: a pose off the hanging one with room in both motors (holding it takes 36 of 255
#: counts a joint; at (-30, 60) deg, the default set point, joint 1 needs 215 and a
#: push saturates it)
POSE_RAD = (-math.pi / 2.0, math.pi / 2.0)
ADMITTANCE = ['controller.mode:=admittance', 'controller.observer_gain_per_s:=50.0',
              f'controller.compensator.standstill_error_band_rad:={STANDSTILL_BAND_RAD}',
              f'trajectory.joint1.target_rad:={POSE_RAD[0]}',
              f'trajectory.joint2.target_rad:={POSE_RAD[1]}']
PUSH_AT_S, PUSH_FOR_S = 3.0, 3.0


def test_the_virtual_system_alone_is_the_mass_spring_damper():
    """A constant 3 N along y, no estimate in the way (the joints moving): the offset
    follows the critically damped step response of M x'' + D x' + K x = F within 1 % of
    F / K, and settles at F / K; x stays at 0."""
    cfg = AdmittanceConfig()
    axis = cfg.y
    adm = Admittance(cfg, LINKS, (0.2, 0.2), 0.1)
    dt, force = 1e-3, 3.0
    w = axis.damping_n_s_per_m / (2.0 * axis.mass_kg)             # critical: w_n = D / 2M
    assert axis.damping_n_s_per_m ** 2 == pytest.approx(4 * axis.mass_kg *
                                                         axis.stiffness_n_per_m, rel=0.01)
    final = force / axis.stiffness_n_per_m
    worst = 0.0
    for k in range(1, 3001):
        adm.step((0.0, force), dt)
        t = k * dt
        exact = final * (1.0 - (1.0 + w * t) * math.exp(-w * t))
        worst = max(worst, abs(adm.offset_m[1] - exact))
    assert worst < 0.01 * final and adm.offset_m[0] == 0.0
    assert adm.offset_m[1] == pytest.approx(final, rel=1e-3)


def test_the_offset_is_held_within_its_limit_and_off_singular_poses():
    adm = Admittance(AdmittanceConfig(max_offset_m=0.02), LINKS, (0.2, 0.2), 0.1)
    for _ in range(5000):
        adm.step((0.0, -5.0), 1e-3)
    assert math.hypot(*adm.offset_m) == pytest.approx(0.02)
    q, qd, qdd = adm.reference(POSE_RAD, (0.0, 0.0), (0.0, 0.0))
    tip = np.array(forward(*q, *LINKS)) - np.array(forward(*POSE_RAD, *LINKS))
    assert tip == pytest.approx(adm.offset_m, abs=1e-12) and not adm.held
    # an offset that would stretch the arm straight: the one before it is kept, at rest
    straight = Admittance(AdmittanceConfig(max_offset_m=1.0), LINKS, (0.2, 0.2), 0.1)
    reach = sum(LINKS)
    near = (-math.pi / 2.0, 0.5)                       # elbow slightly bent
    before = straight.reference(near, (0.0, 0.0), (0.0, 0.0))[0]
    for _ in range(3000):
        straight.step((0.0, -50.0), 1e-3)               # pulled down, past full reach
        q = straight.reference(near, (0.0, 0.0), (0.0, 0.0))[0]
    assert straight.held and abs(math.sin(q[1])) >= AdmittanceConfig().singular_margin
    assert math.hypot(*forward(*q, *LINKS)) < reach and q != before


def test_a_joint_estimate_is_taken_after_it_has_slid_and_kept_within_the_band_else():
    """Per joint: the estimate is taken once the joint has slid one way for trust_s;
    a shorter slip, or one that turns, takes nothing that lies within the static
    friction band of what was taken; standing, a change beyond the band (a push on a
    stuck arm, a release) moves the torque taken into the band, by the least it can."""
    band, trust_s, dt = (0.2, 0.2), 0.14, 1e-3
    adm = Admittance(AdmittanceConfig(), LINKS, band, 0.1, trust_s)
    push = (0.0, -3.0)
    tau = tuple(jacobian(*POSE_RAD, *LINKS).T @ np.array(push))
    moving, still = (0.5, 0.5), (0.0, 0.0)
    for _ in range(round(trust_s / dt) - 1):          # sliding, not yet for trust_s
        adm.update(tau, POSE_RAD, moving, dt)
    assert adm.taken_nm == pytest.approx([t - math.copysign(b, t) for t, b in zip(tau, band)])
    adm.update(tau, POSE_RAD, moving, dt)             # trust_s of sliding: taken
    assert adm.force_n == pytest.approx(push)
    ghost = (tau[0] + 0.15, tau[1] - 0.15)            # friction holding, within the band
    for qd in [still] * 50 + [moving] * 100 + [(-0.5, -0.5)] * 100:   # stick-slip
        adm.update(ghost, POSE_RAD, qd, dt)
        assert adm.force_n == pytest.approx(push)
    released = (0.3, -0.3)                            # beyond the band from the push
    adm.update(released, POSE_RAD, still, dt)
    nearest = tuple(r - math.copysign(b, r - t) for r, t, b in zip(released, tau, band))
    assert adm.taken_nm == pytest.approx(nearest, abs=1e-12)
    assert adm.force_n == pytest.approx(tip_force(*POSE_RAD, *LINKS, nearest), abs=1e-12)
    small = (0.02, -0.02)                             # below the force threshold: 0
    for _ in range(round(trust_s / dt)):
        adm.update(small, POSE_RAD, moving, dt)
    assert math.hypot(*tip_force(*POSE_RAD, *LINKS, small)) < \
        AdmittanceConfig().force_threshold_n and adm.force_n == (0.0, 0.0)
    assert ControllerConfig(mode='admittance',
                            observer_gain_per_s=50.0).estimate_settle_s() == pytest.approx(0.14)


def test_unstable_unpassive_and_too_fast_settings_are_refused():
    with pytest.raises(ParameterError, match='observer_gain_per_s'):
        ControllerConfig(mode='admittance')
    with pytest.raises(ParameterError, match='mass_kg'):
        AxisAdmittance(mass_kg=0.0)
    with pytest.raises(ParameterError, match='damping_n_s_per_m'):
        AxisAdmittance(damping_n_s_per_m=-1.0)
    with pytest.raises(ParameterError, match='stiffness_n_per_m'):
        AxisAdmittance(stiffness_n_per_m=-1.0)
    fast = AdmittanceConfig(y=AxisAdmittance(mass_kg=0.1, damping_n_s_per_m=19.0,
                                             stiffness_n_per_m=60.0))
    with pytest.raises(ParameterError, match=r'admittance\.y.*delay') as err:
        ControllerConfig(mode='admittance', observer_gain_per_s=50.0, admittance=fast)
    assert f'> {MAX_POLE_DELAY_RAD:g}' in str(err.value)
    ok = ControllerConfig(mode='admittance', observer_gain_per_s=50.0)
    assert ok.estimate_delay_s() == pytest.approx(0.06)
    with pytest.raises(ParameterError, match='observer_gain_per_s'):
        ControllerConfig(mode='admittance', observer_gain_per_s=50.0, location='device')


def test_the_compiled_batch_refuses_admittance():
    scenario = build_scenario(None, ADMITTANCE, 0.1)
    assert not compatible(scenario)
    with pytest.raises(ParameterError, match='controller.mode'):
        simulate_batch([scenario])


def push_run(force_y_n):
    """The offline loop: the arm at POSE_RAD in mode admittance, ``force_y_n`` along y at
    the tip from PUSH_AT_S for PUSH_FOR_S, measured by simulated_push_response."""
    scenario = build_scenario(None, [*ADMITTANCE, f'plant.push_force_n:=[0.0, {force_y_n}]',
                                     f'plant.push_start_s:={PUSH_AT_S}',
                                     f'plant.push_duration_s:={PUSH_FOR_S}'], 9.0)
    return simulated_push_response(scenario, simulate(scenario))


def figure(label, r):
    print(f'FIGURE {label} estimate_100ms={np.round(r.estimate_n, 3).tolist()} '
          f'({r.estimate_error_percent:.1f} %) '
          f'steady_mm={np.round(np.array(r.steady_offset_m) * 1e3, 2).tolist()} '
          f'({r.steady_error_percent:.1f} % of F/K) '
          f'p2p_mm={r.steady_peak_to_peak_m * 1e3:.2f} '
          f'F_over_K_mm={np.round(np.array(r.expected_offset_m) * 1e3, 1).tolist()} '
          f'back_mm={r.returned_within_m * 1e3:.2f}')


@pytest.mark.parametrize('force_y_n', [-3.0, 3.0, -2.0])
def test_a_push_beyond_static_friction_is_yielded_to_and_the_arm_comes_back(force_y_n):
    """3 N down, 3 N up and 2 N down at the tip (0.69 and 0.46 N m a joint, three and
    two times Table 2's static friction), the default M, D, K: every one of the issue's
    aims (measured: the estimate 100 ms after the step 3.1, 0.7 and 4.3 % off the push;
    the tip at F / K within 2.3, 2.3 and 5.6 % over the push's last second; peak to
    peak over its last 0.5 s 0.11, 1.53 and 0 mm, within 10 % of F / K; back within
    0.87, 0.44 and 0.56 mm of the target from 2 s after the release to the end)."""
    r = push_run(force_y_n)
    figure(f'admittance_{force_y_n:+.0f}N', r)
    final = abs(r.expected_offset_m[1])
    assert r.estimate_error_percent <= 10.0
    assert r.steady_error_percent <= 10.0
    assert r.steady_peak_to_peak_m <= 0.1 * final
    assert r.returned_within_m <= 1e-3


def test_a_push_within_static_friction_is_not_seen_and_moves_nothing():
    """1 N down at the tip is 0.23 N m a joint at this pose, as much as Table 2's static
    friction (0.229 N m; on this arm a 1 N push is within joint 2's at every pose, L2
    being 0.23 m): the arm hardly slips under it, and what neither the encoder nor the
    command shows no estimate can: 100 ms after the step the estimate is 79 % off, the
    virtual system does not yield (the tip 93 % short of F / K), and the arm stays
    within 1.4 mm of its target throughout (no ghost walks it away)."""
    r = push_run(-1.0)
    figure('admittance_1N', r)
    assert r.estimate_error_percent > 10.0                   # blind at rest
    assert abs(r.steady_offset_m[1]) < 0.5 * abs(r.expected_offset_m[1])
    assert r.returned_within_m <= 2e-3
