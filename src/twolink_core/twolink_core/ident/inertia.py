"""The arm's inertial base parameters (no ROS): the six numbers its dynamics are linear in,
their regressor, a periodic excitation that makes them well conditioned, the program that
tracks it, and their least-squares fit with standard deviations.

The base parameters are the kernel's plant row (:data:`twolink_core.loop.kernel.PLANT_FIELDS`,
eq. 19-24 with the rotor armature): ``theta = (a, b, d, d22, g1, g2)`` with
``tau = Y(q, qd, qdd) theta``::

    tau1 = a qdd1 + b (c2 (2 qdd1 + qdd2) - s2 (qd2^2 + 2 qd1 qd2)) + d qdd2
           + g1 cos q1 + g2 cos(q1 + q2)
    tau2 = b (c2 qdd1 + s2 qd1^2) + d qdd1 + d22 qdd2 + g2 cos(q1 + q2)

(Gautier and Khalil's base parameters of a planar two-link arm whose links have their
centres of mass on their axes, as the model's bars and point masses do; an offset centre
would add two more.) The excitation is a
finite Fourier series per joint (Swevers et al.), periodic, so the measured angles are
fitted on the same harmonics and differentiated exactly: no numerical differentiation of
encoder counts. The joint torque is the motor's, ``k_tau (V - k_emf qd)``, less the
friction of eq. (42) (the friction identification's, :mod:`twolink_core.ident.fit`): the
friction is taken as known rather than fitted jointly, because its Stribeck part is not
linear in its parameters and near a velocity reversal it is set-valued; samples slower
than :data:`SLOW_RAD_S` are left out for that reason.
"""
from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np
from numpy.typing import NDArray

from twolink_core.control.pid import Pid
from twolink_core.control.pid import PidGains
from twolink_core.errors import ParameterError
from twolink_core.ident.program import HANGING
from twolink_core.ident.program import IdentificationPlan
from twolink_core.loop import kernel
from twolink_core.model.dynamics import plant_row
from twolink_core.model.friction import stribeck
from twolink_core.model.params import RobotParams

BASE_FIELDS = kernel.PLANT_FIELDS[:6]
#: samples with a joint slower than this [rad/s] are left out of that joint's rows
SLOW_RAD_S = 0.05
#: an excitation scaled below this share of its position/speed-limited amplitude to meet
#: the voltage limit excites too little to be worth it
MIN_AMPLITUDE_SHARE = 0.25


def regressor(q: NDArray, qd: NDArray, qdd: NDArray) -> NDArray:
    """``Y`` of ``tau = Y theta`` for samples (n, 2) of angles, rates, accelerations:
    shape (n, 2, 6), columns in :data:`BASE_FIELDS` order."""
    q, qd, qdd = (np.atleast_2d(np.asarray(x, dtype=float)) for x in (q, qd, qdd))
    c1, c12 = np.cos(q[:, 0]), np.cos(q[:, 0] + q[:, 1])
    c2, s2 = np.cos(q[:, 1]), np.sin(q[:, 1])
    a1, a2, w1, w2 = qdd[:, 0], qdd[:, 1], qd[:, 0], qd[:, 1]
    y = np.zeros((len(q), 2, 6))
    y[:, 0, 0] = a1
    y[:, 0, 1] = c2 * (2.0 * a1 + a2) - s2 * (w2 * w2 + 2.0 * w1 * w2)
    y[:, 0, 2] = a2
    y[:, 0, 4] = c1
    y[:, 0, 5] = c12
    y[:, 1, 1] = c2 * a1 + s2 * w1 * w1
    y[:, 1, 2] = a1
    y[:, 1, 3] = a2
    y[:, 1, 5] = c12
    return y


def base_parameters(robot: RobotParams) -> NDArray:
    """The true base parameters of a robot's model (its plant row's first six)."""
    return np.array(plant_row(robot)[:6])


@dataclass(frozen=True)
class Excitation:
    """``q_j(t) = centre_j + sum_k sin_jk sin(k w t) + cos_jk cos(k w t)``, ``w = 2 pi /
    period_s``, k = 1..harmonics [rad]."""

    period_s: float
    centre: tuple
    sin: NDArray                   #: (2, harmonics) [rad]
    cos: NDArray                   #: (2, harmonics) [rad]

    def at(self, t) -> tuple[NDArray, NDArray, NDArray]:
        """Angles, rates and accelerations at times ``t`` [s]: each (n, 2)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        k = np.arange(1, self.sin.shape[1] + 1)
        wk = 2.0 * math.pi / self.period_s * k
        s, c = np.sin(np.outer(t, wk)), np.cos(np.outer(t, wk))
        q = np.asarray(self.centre) + s @ self.sin.T + c @ self.cos.T
        qd = (c * wk) @ self.sin.T - (s * wk) @ self.cos.T
        qdd = -(s * wk ** 2) @ self.sin.T - (c * wk ** 2) @ self.cos.T
        return q, qd, qdd


def condition(excitation: Excitation, scale: NDArray, samples: int = 400) -> float:
    """Condition number of the stacked regressor over one period, each column scaled by
    ``scale`` (the nominal parameters: the conditioning of relative errors)."""
    t = np.linspace(0.0, excitation.period_s, samples, endpoint=False)
    y = regressor(*excitation.at(t)).reshape(-1, 6) * scale
    return float(np.linalg.cond(y))


class MotorVolts:
    """The voltage the nominal model needs for a motion: inverse dynamics (eq. 15-24),
    plus eq. 42's friction, through the motor line. One sample at a time (:meth:`at`,
    every control sample: the kernel's inverse dynamics) or many (:meth:`__call__`: the
    regressor times the base parameters, the same sums over arrays)."""

    def __init__(self, robot: RobotParams) -> None:
        self.row = plant_row(robot)
        self.theta = base_parameters(robot)
        self.joint_friction = (robot.friction.joint1, robot.friction.joint2)
        self.friction = tuple(kernel.stribeck_row(p) for p in self.joint_friction)
        self.per_volt = robot.motor.torque_per_volt
        self.back_emf = robot.motor.back_emf_v_s_rad

    def at(self, q, qd, qdd) -> tuple[float, float]:
        tau = kernel.inverse_dynamics(self.row, *q, *qd, *qdd)
        return tuple((tau[j] + kernel.stribeck(qd[j], self.friction[j])) / self.per_volt
                     + self.back_emf * qd[j] for j in (0, 1))

    def __call__(self, q, qd, qdd) -> NDArray:
        """(n, 2) [V] for samples (n, 2)."""
        qd = np.atleast_2d(np.asarray(qd, dtype=float))
        tau = regressor(q, qd, qdd) @ self.theta
        friction = np.column_stack([stribeck(qd[:, j], self.joint_friction[j])
                                    for j in (0, 1)])
        return (tau + friction) / self.per_volt + self.back_emf * qd


def motor_volts(robot: RobotParams, q, qd, qdd) -> NDArray:
    """:class:`MotorVolts` of ``robot`` for samples (n, 2): (n, 2) [V]."""
    return MotorVolts(robot)(q, qd, qdd)


def design_excitation(robot: RobotParams, period_s: float = 10.0, harmonics: int = 4,
                      half_range_rad: tuple = (1.2, 1.5), max_speed_rad_s: float = 2.0,
                      max_volts: float = 10.0, candidates: int = 200,
                      seed: int = 0) -> Excitation:
    """The best conditioned of ``candidates`` random excitations about the hanging pose,
    each scaled to stay within ``half_range_rad`` of it per joint, below
    ``max_speed_rad_s`` and below ``max_volts`` on the nominal model."""
    rng = np.random.default_rng(seed)
    scale = base_parameters(robot)
    volts_of = MotorVolts(robot)
    t = np.linspace(0.0, period_s, 1000, endpoint=False)
    margin = 0.98                  # the limits hold between the samples too
    best, best_cond = None, math.inf
    for _ in range(candidates):
        k = np.arange(1, harmonics + 1)
        raw_s, raw_c = (rng.normal(size=(2, harmonics)) / k for _ in range(2))
        exc = Excitation(period_s, HANGING, raw_s, raw_c)
        q, qd, _ = exc.at(t)
        factor = margin * min(min(half_range_rad[j] / np.max(np.abs(q[:, j] - HANGING[j])),
                         max_speed_rad_s / np.max(np.abs(qd[:, j]))) for j in (0, 1))
        exc = Excitation(period_s, HANGING, raw_s * factor, raw_c * factor)
        # smaller until the nominal model's voltage is within the limit (not in proportion
        # to the amplitude: gravity's share does not shrink with it); a candidate that
        # would keep less than MIN_AMPLITUDE_SHARE of its amplitude is dropped
        share = 1.0
        while (volts := np.max(np.abs(volts_of(*exc.at(t[::10])))) / margin) > max_volts:
            shrink = max(0.5, max_volts / volts)
            share *= shrink
            if share < MIN_AMPLITUDE_SHARE:
                break
            exc = Excitation(period_s, HANGING, exc.sin * shrink, exc.cos * shrink)
        if share < MIN_AMPLITUDE_SHARE:
            continue
        cond = condition(exc, scale)
        if cond < best_cond:
            best, best_cond = exc, cond
    if best is None:
        raise ParameterError('max_volts', max_volts, 'no excitation of the nominal model '
                             'stays within it (gravity alone needs more): raise it or '
                             'narrow half_range_rad')
    return best


class ExcitationProgram:
    """The excitation as a controller (``command(t, q, qd)`` -> PWM per joint, the
    interface of :class:`~twolink_core.ident.program.IdentificationProgram`, which
    :func:`~twolink_core.ident.program.run_offline` runs): a PID per joint with the
    nominal model's voltage as feedforward tracks ``fade_s`` of blend from the hanging
    pose into the excitation, then ``periods`` whole periods of it."""

    def __init__(self, excitation: Excitation, robot: RobotParams, control_period_s: float,
                 periods: int = 3, fade_s: float = 3.0) -> None:
        self.excitation, self.robot, self.dt = excitation, robot, control_period_s
        self.periods, self.fade_s = periods, fade_s
        plan = IdentificationPlan()
        vmax = robot.driver.supply_voltage_v
        self.vmax = vmax
        self.v_per_count = vmax / robot.driver.pwm_max_counts
        self.pids = [Pid(PidGains(p=plan.hold_kp[j], i=plan.hold_ki[j], d=plan.hold_kd[j],
                                  u_clamp_max=vmax, u_clamp_min=-vmax)) for j in (0, 1)]
        self.segments: list = []
        self._t = 0.0
        self._volts = MotorVolts(robot)

    def total_s(self) -> float:
        return self.fade_s + self.periods * self.excitation.period_s

    @property
    def done(self) -> bool:
        return self._t >= self.total_s()

    def reference(self, t: float) -> tuple[NDArray, NDArray, NDArray]:
        """The tracked reference at ``t``: (q, qd, qdd), each (2,)."""
        q, qd, qdd = (x[0] for x in self.excitation.at(t - self.fade_s))
        if t >= self.fade_s:
            return q, qd, qdd
        # quintic blend w(s), s = t / fade_s: q_ref = H + w (q_exc - H)
        s = max(0.0, t / self.fade_s)
        w = s ** 3 * (10.0 - 15.0 * s + 6.0 * s * s)
        wd = 30.0 * s * s * (1.0 - s) ** 2 / self.fade_s
        wdd = 60.0 * s * (1.0 - s) * (1.0 - 2.0 * s) / self.fade_s ** 2
        e = q - np.asarray(HANGING)
        return (np.asarray(HANGING) + w * e, wd * e + w * qd,
                wdd * e + 2.0 * wd * qd + w * qdd)

    def command(self, t: float, q: tuple, qd: tuple) -> tuple[float, float]:
        self._t = t
        ref, vref, aref = self.reference(t)
        ff = self._volts.at(ref, vref, aref)
        out = []
        for j in (0, 1):
            u = self.pids[j].update(ref[j] - q[j], self.dt, error_dot=vref[j] - qd[j],
                                    offset=ff[j])
            out.append(kernel.clamp(u + ff[j], -self.vmax, self.vmax) / self.v_per_count)
        return out[0], out[1]


@dataclass(frozen=True)
class BaseFit:
    """The fitted base parameters and their evidence."""

    theta: NDArray                 #: :data:`BASE_FIELDS` [kg m^2 (four), N m (two)]
    std: NDArray                   #: their standard deviations
    residual_rms_nm: float         #: of the joint torques
    condition: float               #: of the stacked regressor, columns scaled by theta
    rows: int                      #: torque samples used
    #: ``b g / (l1 g2)``: 1 for the model's arm (both are m2 lg2, times l1 and g), so how
    #: far from 1 it is checks the fit and the model's assumptions
    b_over_g2_ratio: float

    def controller_section(self) -> dict:
        """The ``/**/controller`` section of a parameter file whose feedforward takes this
        model (``controller.model_base_parameters``; the plant keeps its own)."""
        return {'ros__parameters': {'controller': {
            'model_base_parameters': [float(x) for x in self.theta]}}}

    def to_dict(self) -> dict:
        return {'theta': dict(zip(BASE_FIELDS, self.theta.tolist())),
                'std': dict(zip(BASE_FIELDS, self.std.tolist())),
                'residual_rms_nm': self.residual_rms_nm, 'condition': self.condition,
                'rows': self.rows, 'b_over_g2_ratio': self.b_over_g2_ratio}


def fourier_fit(t: NDArray, x: NDArray, period_s: float, harmonics: int
                ) -> tuple[NDArray, NDArray, NDArray]:
    """Least squares of samples ``x`` (n,) at ``t`` on a constant and ``harmonics``
    harmonics of ``period_s``: the fitted values and their first two derivatives."""
    wk = 2.0 * math.pi / period_s * np.arange(1, harmonics + 1)
    s, c = np.sin(np.outer(t, wk)), np.cos(np.outer(t, wk))
    basis = np.hstack([np.ones((len(t), 1)), s, c])
    coef, *_ = np.linalg.lstsq(basis, x, rcond=None)
    a, b = coef[1:harmonics + 1], coef[harmonics + 1:]
    value = basis @ coef
    rate = (c * wk) @ a - (s * wk) @ b
    accel = -(s * wk ** 2) @ a - (c * wk ** 2) @ b
    return value, rate, accel


def fit_base_parameters(record, robot: RobotParams, program: ExcitationProgram,
                        harmonics: int = 12) -> BaseFit:
    """Least squares of the base parameters from a record of ``program`` (whole periods
    after its fade): the angles fitted on ``harmonics`` harmonics of the period, the
    torques from the voltages through the motor line less ``robot``'s friction (the
    identified one). Standard deviations from the residual, as Gautier's weighted least
    squares does with one weight."""
    t = np.asarray(record.time)
    keep = t >= program.fade_s
    t, q_meas, volts = t[keep], np.asarray(record.position)[keep], \
        np.asarray(record.voltage)[keep]
    period = program.excitation.period_s
    tt = t - program.fade_s
    fits = [fourier_fit(tt, q_meas[:, j], period, harmonics) for j in (0, 1)]
    q, qd, qdd = (np.stack([f[k] for f in fits], axis=1) for k in range(3))
    motor = robot.motor
    tau = np.empty_like(q)
    for j, friction in enumerate((robot.friction.joint1, robot.friction.joint2)):
        tau[:, j] = motor.torque_per_volt * (volts[:, j] - motor.back_emf_v_s_rad
                                             * qd[:, j]) - stribeck(qd[:, j], friction)
    y = regressor(q, qd, qdd)
    use = np.abs(qd) >= SLOW_RAD_S                     # (n, 2): per joint's row
    ys, taus = y[use], tau[use]
    theta, *_ = np.linalg.lstsq(ys, taus, rcond=None)
    residual = taus - ys @ theta
    dof = max(1, len(taus) - 6)
    sigma2 = float(residual @ residual) / dof
    cov = sigma2 * np.linalg.inv(ys.T @ ys)
    arm = robot.arm
    ratio = float(theta[1] * arm.gravity_m_s2 / (arm.link1_length_m * theta[5]))
    return BaseFit(theta, np.sqrt(np.diag(cov)), math.sqrt(sigma2),
                   float(np.linalg.cond(ys * theta)), int(len(taus)), ratio)
