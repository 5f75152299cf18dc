"""Friction (eq. 42, LuGre), the Table 2 conversion, the motor, and the plant integrator."""
import math

import numpy as np
import pytest

from twolink_core.model import motor
from twolink_core.model.dynamics import plant_row
from twolink_core.model.friction import lugre_rates
from twolink_core.model.friction import stribeck
from twolink_core.model.friction import stribeck_scalar
from twolink_core.model.params import DriverParams
from twolink_core.model.params import FrictionParams
from twolink_core.model.params import MotorParams
from twolink_core.model.params import PwmFrictionTable
from twolink_core.model.params import RobotParams
from twolink_core.model.params import StribeckParams
from twolink_core.model.plant import Plant

FRIC = StribeckParams(fs_pos=0.3, fc_pos=0.2, fv_pos=0.05, vs_pos=0.1,
                      fs_neg=0.25, fc_neg=0.15, fv_neg=0.04, vs_neg=0.2)


def test_stribeck_eq42_values_and_asymmetry():
    assert stribeck(0.0, FRIC) == 0.0
    assert stribeck(1e-9, FRIC) == pytest.approx(0.3, rel=1e-6)      # Fs at v -> 0+
    assert stribeck(-1e-9, FRIC) == pytest.approx(-0.25, rel=1e-6)   # -Fs- at v -> 0-
    v = 0.37
    assert stribeck(v, FRIC) == pytest.approx(0.2 + 0.1 * math.exp(-v / 0.1) + 0.05 * v)
    assert stribeck(-v, FRIC) == pytest.approx(-(0.15 + 0.1 * math.exp(-v / 0.2)) - 0.04 * v)
    vs = np.linspace(-2, 2, 41)
    assert np.allclose(stribeck(vs, FRIC), [stribeck_scalar(x, FRIC) for x in vs])


def test_table2_conversion_round_trip_and_values():
    m, d = MotorParams(), DriverParams()
    torque = PwmFrictionTable().to_torque(m, d)
    # 39 counts of 255 at 12 V on a 1.5 N*m stall motor
    assert torque.fs_pos == pytest.approx(39 / 255 * 1.5)
    assert torque.vs_pos == pytest.approx(math.radians(1.765))
    back = PwmFrictionTable.from_torque(torque, m, d)
    for name in ('fs_pos', 'fc_pos', 'fv_pos', 'vs_pos', 'fs_neg', 'fc_neg', 'fv_neg',
                 'vs_neg'):
        assert getattr(back, name) == pytest.approx(getattr(PwmFrictionTable(), name))
    assert torque.fv_pos > 0 and torque.fv_neg > torque.fv_pos


def test_motor_data_sheet_line():
    m = MotorParams()
    assert motor.motor_torque(12.0, 0.0, m) == pytest.approx(1.5)
    assert motor.motor_torque(12.0, m.no_load_speed_rad_s, m) == pytest.approx(0.0)
    assert motor.voltage_for_torque(motor.motor_torque(5.0, 2.0, m), 2.0, m) == \
        pytest.approx(5.0)


@pytest.mark.parametrize('pwm,duty', [(0.0, 0), (100.4, 100), (100.5, 101), (-100.5, -101),
                                      (300.0, 255), (-1e9, -255), (254.6, 255)])
def test_driver_clamps_and_rounds(pwm, duty):
    d = DriverParams()
    assert motor.pwm_to_duty(pwm, d) == duty
    assert motor.pwm_to_voltage(pwm, d) == pytest.approx(duty * 12.0 / 255)


def hold_robot(**friction):
    """An arm with gravity off, so a constant voltage is a constant applied torque."""
    base = RobotParams()
    return base.replace(arm=base.arm.replace(gravity_m_s2=0.0),
                        friction=FrictionParams(**friction))


def volts_for_torque(torque):
    return torque / MotorParams().torque_per_volt


def test_plant_sticks_below_breakaway_without_chatter():
    robot = hold_robot()
    fs = robot.friction.joint1.fs_pos
    plant = Plant(robot, 1e-3, position=(0.2, -0.4))
    for _ in range(2000):
        plant.step(volts_for_torque(0.95 * fs), -volts_for_torque(0.95 * fs))
        assert plant.velocity == (0.0, 0.0)             # exactly at rest: no chattering
    assert plant.position == (0.2, -0.4)
    assert plant.snapshot().stuck == (True, True)


def test_plant_breaks_away_above_breakaway_and_slides_in_that_direction():
    robot = hold_robot()
    fs = robot.friction.joint1.fs_pos
    plant = Plant(robot, 1e-3)
    for _ in range(200):
        plant.step(volts_for_torque(1.1 * fs), 0.0)
    assert plant.velocity[0] > 0.0 and plant.position[0] > 0.0
    assert plant.velocity[1] == 0.0                     # joint 2 held by its own friction


def test_plant_comes_to_rest_and_stays():
    plant = Plant(hold_robot(), 1e-3, velocity=(2.0, -3.0))
    for _ in range(3000):
        plant.step(0.0, 0.0)
    assert plant.velocity == (0.0, 0.0)
    resting = plant.position
    for _ in range(500):
        plant.step(0.0, 0.0)
    assert plant.position == resting


def test_gravity_holds_below_breakaway_and_falls_above():
    robot = RobotParams()
    hanging = Plant(robot, 1e-3, position=(-math.pi / 2, 0.0))
    for _ in range(500):
        hanging.step(0.0, 0.0)
    assert hanging.velocity == (0.0, 0.0)
    horizontal = Plant(robot, 1e-3, position=(0.0, 0.0))
    for _ in range(500):
        horizontal.step(0.0, 0.0)
    assert horizontal.position[0] < -0.1                # 1.46 N*m of gravity > Fs


def test_lugre_steady_state_is_the_stribeck_curve():
    p = FRIC
    for v in (0.05, 0.3, 1.0, -0.2, -1.5):
        z = (p.fc_pos + (p.fs_pos - p.fc_pos) * math.exp(-abs(v) / p.vs_pos)) \
            if v > 0 else -(p.fc_neg + (p.fs_neg - p.fc_neg) * math.exp(-abs(v) / p.vs_neg))
        z /= 2000.0
        z_dot, force = lugre_rates(v, z, p, 2000.0, 2.0)
        assert z_dot == pytest.approx(0.0, abs=1e-12)
        assert force == pytest.approx(stribeck_scalar(v, p), rel=1e-12)


def test_lugre_plant_holds_below_breakaway_with_bounded_creep():
    robot = hold_robot(model='lugre')
    fs = robot.friction.joint1.fs_pos
    plant = Plant(robot, 1e-3, substeps=10)
    for _ in range(2000):
        plant.step(volts_for_torque(0.8 * fs), 0.0)
    settled = plant.position[0]
    for _ in range(2000):
        plant.step(volts_for_torque(0.8 * fs), 0.0)
    # pre-sliding only: about one encoder count (0.96 mrad) of bristle deflection and
    # transient, then no creep at all
    assert 0.0 < settled < 2e-3
    assert abs(plant.position[0] - settled) < 1e-9
    slide = Plant(robot, 1e-3, substeps=10)
    for _ in range(500):
        slide.step(volts_for_torque(1.5 * fs), 0.0)
    assert slide.velocity[0] > 0.1


def test_frictionless_plant_matches_rigid_body_rk4():
    from twolink_core.model import dynamics as dyn
    robot = RobotParams(friction=FrictionParams(model='none'))
    plant = Plant(robot, 1e-3, position=(0.3, -0.2))
    mp = robot.motor
    volts = np.array([3.0, -2.0])

    def tau(q, qd):
        return mp.torque_per_volt * (volts - mp.back_emf_v_s_rad * qd)
    q, qd = dyn.integrate(plant.model, [0.3, -0.2], [0.0, 0.0], tau, 1e-3, 500)
    for _ in range(500):
        plant.step(*volts)
    assert np.allclose(plant.position, q[-1], atol=1e-12)
    assert np.allclose(plant.velocity, qd[-1], atol=1e-12)


@pytest.mark.parametrize('model', ['stribeck', 'none'])
def test_compiled_plant_step_equals_scalar_plant(model):
    """The kernel's plant sub-step compiled by numba (as the batch runs it) against the
    same function as plain Python (as Plant runs it), random poses and voltages."""
    from twolink_core.loop import kernel
    numba = pytest.importorskip('numba')
    @numba.njit
    def compiled(p, fr1, fr2, on, h, v1, v2, q1, q2, qd1, qd2):
        return kernel.plant_substep(p, fr1, fr2, on, h, v1, v2, q1, q2, qd1, qd2)[:4]
    rng = np.random.default_rng(3)
    robot = RobotParams(friction=FrictionParams(model=model))
    p = np.array(plant_row(robot))
    fr1 = np.array(kernel.stribeck_row(robot.friction.joint1))
    fr2 = np.array(kernel.stribeck_row(robot.friction.joint2))
    for q0 in rng.uniform(-1.5, 1.5, (6, 2)):
        plant = Plant(robot, 1e-3, position=q0)
        state = (float(q0[0]), float(q0[1]), 0.0, 0.0)
        for k in range(1500):
            volts = 12.0 * np.sin(0.004 * k + np.array([0.0, 1.0]) + q0[0])
            plant.step(*volts)
            state = compiled(p, fr1, fr2, model == 'stribeck', 1e-3,
                             float(volts[0]), float(volts[1]), *state)
        assert state == plant.position + plant.velocity


def test_plant_stays_bounded_under_random_switching_voltages():
    """A command that jumps between random voltages every step (a fuzzer, a broken
    controller) keeps the arm physical. Before the Stribeck exponent was clamped on the
    frozen side, an RK4 stage whose velocity crossed zero saw friction grow as
    exp(|v| / vs) and the plant blew up within a few hundred steps (found by the
    realtime fuzz test)."""
    import random

    from twolink_core.model.params import RobotParams
    for seed in range(5):
        rng = random.Random(seed)
        plant = Plant(RobotParams(), 0.001, 1, (-math.pi / 2, 0.0))
        fastest = 0.0
        for _ in range(3000):
            if rng.random() < 0.5:
                plant.step(rng.uniform(-12.0, 12.0), rng.uniform(-12.0, 12.0))
            else:
                plant.step(*plant.voltage)
            fastest = max(fastest, abs(plant.qd1), abs(plant.qd2))
        # no-load speed at 12 V is 10.5 rad/s; the random drive averages far less
        assert math.isfinite(fastest) and fastest < 10.5, (seed, fastest)


def test_a_joint_stopped_at_a_reversal_leaves_its_neighbours_momentum():
    """kernel.end_of_substep: the stopped joint's overshoot is taken back by an impulse at
    that joint alone, so the other keeps M_ik qd_k + M_ii qd_i; a locked neighbour keeps
    its zero (its friction held it)."""
    from twolink_core.loop import kernel
    p = plant_row(RobotParams())
    q2 = 0.3
    m11 = p[kernel.P_A] + 2.0 * p[kernel.P_B] * math.cos(q2)
    m12 = p[kernel.P_D] + p[kernel.P_B] * math.cos(q2)
    m22 = p[kernel.P_D22]
    # joint 1 slid on its + side and overshot to -0.01 rad/s: it stops, joint 2 keeps p2
    qd1, qd2 = kernel.end_of_substep(p, q2, -0.01, 0.2, False, False, 1.0, 1.0)
    assert qd1 == 0.0
    assert m12 * qd1 + m22 * qd2 == pytest.approx(m12 * -0.01 + m22 * 0.2, rel=1e-12)
    # joint 2 overshot: joint 1 keeps p1
    qd1, qd2 = kernel.end_of_substep(p, q2, 0.5, 0.02, False, False, 1.0, -1.0)
    assert qd2 == 0.0
    assert m11 * qd1 + m12 * qd2 == pytest.approx(m11 * 0.5 + m12 * 0.02, rel=1e-12)
    # a locked neighbour stays at rest; both reversing: both at rest; no reversal: as is
    assert kernel.end_of_substep(p, q2, -0.01, 0.0, False, True, 1.0, 1.0) == (0.0, 0.0)
    assert kernel.end_of_substep(p, q2, -0.01, 0.01, False, False, 1.0, -1.0) == (0.0, 0.0)
    assert kernel.end_of_substep(p, q2, 0.3, -0.2, False, False, 1.0, -1.0) == (0.3, -0.2)
