"""PID (eq. 41), the paper's Table 3 preset, the compensator (eq. 42) and feedforward."""
import math

import numpy as np
import pytest

from twolink_core.control.bench import BenchConfig
from twolink_core.control.bench import sweep_pwm
from twolink_core.control.controller import ArmController
from twolink_core.control.controller import CompensatorConfig
from twolink_core.control.controller import ControllerConfig
from twolink_core.control.pid import PaperPidGains
from twolink_core.control.pid import Pid
from twolink_core.control.pid import PidGains
from twolink_core.errors import ParameterError
from twolink_core.model.dynamics import ArmModel
from twolink_core.model.dynamics import inverse_dynamics
from twolink_core.model.params import DriverParams
from twolink_core.model.params import RobotParams

NO_LIMIT = dict(u_clamp_max=1e6, u_clamp_min=-1e6, antiwindup_strategy='none')


def test_p_only_i_only_d_only():
    p = Pid(PidGains(p=2.0, i=0.0, d=0.0, **NO_LIMIT))
    assert p.update(0.5, 0.01) == pytest.approx(1.0)
    i = Pid(PidGains(p=0.0, i=10.0, d=0.0, **NO_LIMIT))
    outs = [i.update(1.0, 0.01) for _ in range(3)]
    assert outs == pytest.approx([0.1, 0.2, 0.3])
    d = Pid(PidGains(p=0.0, i=0.0, d=3.0, **NO_LIMIT))
    assert d.update(1.0, 0.01, error_dot=2.0) == pytest.approx(6.0)
    assert d.update(1.0, 0.01) == pytest.approx(0.0)         # difference: unchanged error


def test_no_derivative_kick_with_measured_velocity():
    pid = Pid(PidGains(p=1.0, i=0.0, d=5.0, **NO_LIMIT))
    pid.update(0.0, 0.001, error_dot=0.0)
    # a reference step of 1 rad: error jumps, measured velocity is still zero
    assert pid.update(1.0, 0.001, error_dot=0.0) == pytest.approx(1.0)


def test_saturation_and_anti_windup():
    limits = dict(p=1.0, i=100.0, d=0.0, u_clamp_max=1.0, u_clamp_min=-1.0)
    wound = Pid(PidGains(**limits, antiwindup_strategy='none'))
    clamped = Pid(PidGains(**limits, antiwindup_strategy='conditional_integration'))
    tracked = Pid(PidGains(**limits, antiwindup_strategy='back_calculation'))
    for pid in (wound, clamped, tracked):
        for _ in range(1000):                      # 1 s saturated at +1
            assert pid.update(2.0, 0.001) == pytest.approx(1.0)
    # windup: the integral ran to its safety bound (the width of the output range)
    assert wound.i_term == pytest.approx(2.0)
    assert clamped.i_term < 1.0 and tracked.i_term < 1.0
    # after the error reverses, the anti-windup controllers leave saturation at once
    assert clamped.update(-0.5, 0.001) < 1.0 and tracked.update(-0.5, 0.001) < 1.0
    assert wound.update(-0.5, 0.001) == pytest.approx(1.0)


def test_limits_apply_to_total_command_with_offset():
    pid = Pid(PidGains(p=10.0, i=0.0, d=0.0, u_clamp_max=12.0, u_clamp_min=-12.0))
    assert pid.update(1.0, 0.001, offset=5.0) == pytest.approx(7.0)


def test_gain_change_is_bumpless():
    pid = Pid(PidGains(p=0.0, i=10.0, d=0.0, **NO_LIMIT))
    for _ in range(100):
        pid.update(1.0, 0.01)
    before = pid.update(0.0, 0.01)
    pid.set_gains(PidGains(p=0.0, i=50.0, d=0.0, **NO_LIMIT))
    assert pid.update(0.0, 0.01) == pytest.approx(before)


def test_non_finite_input_holds_last_command():
    pid = Pid(PidGains(p=1.0, i=1.0, d=0.0, **NO_LIMIT))
    out = pid.update(0.2, 0.01)
    state = pid.i_term
    assert pid.update(math.nan, 0.01) == out and pid.i_term == state
    assert pid.update(0.1, math.inf) == out


def test_invalid_gains_name_the_field():
    with pytest.raises(ParameterError, match=r'^p=-1'):
        PidGains(p=-1.0)
    with pytest.raises(ParameterError, match='u_clamp_min'):
        PidGains(u_clamp_min=5.0, u_clamp_max=1.0)
    with pytest.raises(ParameterError, match='antiwindup_strategy'):
        PidGains(antiwindup_strategy='magic')


def test_paper_gains_in_si_give_the_same_commands():
    """Table 3 in the paper's units (deg -> counts, per-sample sum and difference) equals
    the SI controller (rad -> V) at the same sample period, through the PWM scale."""
    period = 0.01
    driver = DriverParams()
    paper = PaperPidGains()
    si = paper.to_si(period, driver, u_clamp_max=1e6, u_clamp_min=-1e6,
                     antiwindup_strategy='none')
    pid = Pid(si)
    rng = np.random.default_rng(0)
    errors_rad = rng.normal(0, 0.2, 50)
    total, last = 0.0, math.degrees(errors_rad[0])   # no difference on the first sample
    for e_rad in errors_rad:
        e_deg = math.degrees(e_rad)
        total += e_deg
        paper_counts = paper.kp * e_deg + paper.ki * total + paper.kd * (e_deg - last)
        last = e_deg
        volts = pid.update(e_rad, period)
        assert volts * driver.pwm_max_counts / driver.supply_voltage_v == \
            pytest.approx(paper_counts, rel=1e-9, abs=1e-9)


def test_compensator_velocity_sources():
    comp = CompensatorConfig(velocity_source='measured')
    curve = comp.joint1
    assert comp.voltage(0, 1.0, 0.0, 0.0) == pytest.approx(
        curve.fc_pos + (curve.fs_pos - curve.fc_pos) * math.exp(-1.0 / curve.vs_pos)
        + curve.fv_pos)
    assert comp.voltage(0, 0.05, 1.0, 0.0) == 0.0               # inside the dead zone
    desired = CompensatorConfig(velocity_source='desired')
    assert desired.voltage(0, 0.0, -1.0, 0.0) < 0.0
    hybrid = CompensatorConfig(velocity_source='hybrid')
    band = hybrid.standstill_error_band_rad
    assert hybrid.voltage(0, 0.0, 0.0, band) == pytest.approx(curve.fc_pos)
    assert hybrid.voltage(0, 0.0, 0.0, -band / 2) == pytest.approx(-curve.fc_neg / 2)
    assert hybrid.voltage(0, 5.0, 0.0, 0.0) == 0.0    # ignores measured velocity


def test_feedforward_is_inverse_dynamics_in_volts():
    robot = RobotParams()
    cfg = ControllerConfig(mode='pid_friction_feedforward')
    ctl = ArmController(cfg, robot, 1e-3)
    q, qd, qdd = (0.3, -0.2), (0.5, 1.0), (2.0, -3.0)
    out = ctl.update(q, qd, qdd, q, qd)
    tau = inverse_dynamics(ArmModel.from_params(robot.arm, robot.motor), q, qd, qdd)
    assert np.allclose(out.feedforward, tau / robot.motor.torque_per_volt)


def test_controller_output_is_clamped_to_the_bridge():
    ctl = ArmController(ControllerConfig(mode='pid'), RobotParams(), 1e-3)
    out = ctl.update((3.0, -3.0), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0))
    assert out.pwm == pytest.approx((255.0, -255.0))


def test_the_bench_sweeps_one_joint_and_refuses_what_it_cannot():
    """The friction bench's open-loop PWM (Section 4.1): A sin(2 pi f t) on the joint
    asked for, 0 on the other; a third joint, an amplitude beyond the duty range or no
    frequency are refused naming the field."""
    bench = BenchConfig()
    assert sweep_pwm(2.5, bench) == pytest.approx((255.0, 0.0))       # a quarter period
    assert sweep_pwm(7.5, BenchConfig(joint=2, amplitude_counts=100.0)) == \
        pytest.approx((0.0, -100.0))
    for field, value in (('joint', 3), ('amplitude_counts', 300.0), ('frequency_hz', 0.0)):
        with pytest.raises(ParameterError, match=field):
            BenchConfig(**{field: value})
