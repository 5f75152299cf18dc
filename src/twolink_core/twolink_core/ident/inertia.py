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
would add two more.) The excitation is a finite Fourier series per joint (Swevers et
al.), periodic and well conditioned. The measured angles are smoothed and differentiated
by a local cubic (Savitzky-Golay), the voltages filtered alike: a fit of the angles on
the period's harmonics differentiates exactly only a motion that repeats smoothly, and
a joint that sticks at a reversal (the device's own loop lets it, for up to 0.8 s) put
its smeared corners into the derivatives and the inertias 20-170 % off. The joint
torque is the motor's, ``k_tau (V - k_emf qd)``, less the friction of eq. (42) (the
friction identification's, :mod:`twolink_core.ident.fit`): the friction is taken as
known rather than fitted jointly, because its Stribeck part is not linear in its
parameters and near a velocity reversal it is set-valued; samples slower than
:data:`SLOW_RAD_S`, and those near a stuck joint (:func:`stuck_rows`), are left out for
that reason.
"""
from __future__ import annotations

from dataclasses import dataclass
from dataclasses import replace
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
SLOW_RAD_S = 0.1
#: a joint whose encoder count holds this long [s] is stuck: left out (with a window)
STUCK_S = 0.02
#: the local polynomial that smooths and differentiates the angles: cubic over 0.1 s
SMOOTH_WINDOW_S = 0.1
SMOOTH_ORDER = 3
#: the fit's rows are this far apart [s] (the filtered samples between repeat them)
ROW_STRIDE_S = 0.01
#: the windows (times SMOOTH_WINDOW_S) whose fits say how much the filter moves the result
SENSITIVITY_WINDOWS = (0.6, 1.6)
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


#: the spacing of the excitation's points when the controller tracks it as a trajectory
#: (quintic segments between them: 5e-13 rad from the series at most, measured)
POINT_STEP_S = 0.02


def excitation_points(program: ExcitationProgram, step_s: float = POINT_STEP_S
                      ) -> list[dict]:
    """The program's reference (its fade from the hanging pose, then its periods) as
    trajectory points every ``step_s`` from 0 to :meth:`~ExcitationProgram.total_s`:
    dicts of ``time_s``, ``positions``, ``velocities``, ``accelerations`` (the form of
    :func:`twolink_core.control.point_trajectory.validate`), for a controller that tracks
    it on its own (the device's loop) instead of the program."""
    n = int(math.ceil(program.total_s() / step_s - 1e-9))
    points = []
    for k in range(n + 1):
        t = min(k * step_s, program.total_s())
        q, qd, qdd = program.reference(t)
        points.append({'time_s': t, 'positions': tuple(map(float, q)),
                       'velocities': tuple(map(float, qd)),
                       'accelerations': tuple(map(float, qdd))})
    return points


@dataclass(frozen=True)
class DeviceRecord:
    """What a device reported while its own loop tracked the excitation: the rows of
    :class:`~twolink_core.ident.program.Record` (time from the excitation's start [s],
    encoder angles [rad], the voltage the device put out [V]) and the ticks on which it
    held its reference because the host's points came late (``underrun_ticks``)."""

    time: NDArray
    position: NDArray
    voltage: NDArray
    underrun_ticks: int
    unpaired_samples: int          #: encoder samples without the tick's terms (lost)


def pair_device_samples(start_ns: int, end_ns: int, states, terms, driver) -> DeviceRecord:
    """Pair the encoder samples ``states`` ((stamp_ns, (q1, q2)) each) with the device's
    terms of the same tick (``terms``: (stamp_ns, underrun, (v1, v2)) each; the law's
    voltage, put out as the integer duty :func:`~twolink_core.model.motor.pwm_to_voltage`
    gives), between ``start_ns`` and ``end_ns`` of graph time. Both streams are stamped
    at the device's tick, so samples lost on the way (a busy host) only thin the rows."""
    from twolink_core.model.motor import pwm_to_voltage
    per_count = driver.supply_voltage_v / driver.pwm_max_counts
    volts, held = {}, 0
    for stamp, underrun, v in terms:
        if start_ns <= stamp <= end_ns:
            volts[stamp] = tuple(pwm_to_voltage(x / per_count, driver) for x in v)
            held += bool(underrun)
    rows, lost = [], 0
    for stamp, q in states:
        if not start_ns <= stamp <= end_ns:
            continue
        v = volts.get(stamp)
        if v is None:
            lost += 1
            continue
        rows.append(((stamp - start_ns) / 1e9, tuple(q), v))
    rows.sort()
    return DeviceRecord(np.array([r[0] for r in rows]),
                        np.array([r[1] for r in rows]).reshape(-1, 2),
                        np.array([r[2] for r in rows]).reshape(-1, 2), held, lost)


@dataclass(frozen=True)
class BaseFit:
    """The fitted base parameters and their evidence."""

    theta: NDArray                 #: :data:`BASE_FIELDS` [kg m^2 (four), N m (two)]
    std: NDArray                   #: their standard deviations (noise and filter)
    residual_rms_nm: float         #: of the joint torques
    condition: float               #: of the stacked regressor, columns scaled by theta
    rows: int                      #: torque samples used
    #: ``b g / (l1 g2)``: 1 for the model's arm (both are m2 lg2, times l1 and g), so how
    #: far from 1 it is checks the fit and the model's assumptions
    b_over_g2_ratio: float
    #: per joint, the seconds the encoder count held still for :data:`STUCK_S` or longer
    #: (left out of the fit, with a filter window around each)
    stuck_s: tuple = (0.0, 0.0)
    #: the two parts of ``std``: from the residual, and from changing the filter window
    noise_std: NDArray | None = None
    filter_std: NDArray | None = None

    def controller_section(self) -> dict:
        """The ``/**/controller`` section of a parameter file whose feedforward takes this
        model (``controller.model_base_parameters``; the plant keeps its own)."""
        return {'ros__parameters': {'controller': {
            'model_base_parameters': [float(x) for x in self.theta]}}}

    def to_dict(self) -> dict:
        return {'theta': dict(zip(BASE_FIELDS, self.theta.tolist())),
                'std': dict(zip(BASE_FIELDS, self.std.tolist())),
                'residual_rms_nm': self.residual_rms_nm, 'condition': self.condition,
                'rows': self.rows, 'b_over_g2_ratio': self.b_over_g2_ratio,
                'stuck_s': list(self.stuck_s),
                **{name: dict(zip(BASE_FIELDS, part.tolist()))
                   for name, part in (('noise_std', self.noise_std),
                                      ('filter_std', self.filter_std)) if part is not None}}


def stuck_rows(counts: NDArray, min_samples: int) -> NDArray:
    """Where an encoder count stays the same for at least ``min_samples`` samples in a
    row: a joint static friction holds (eq. 42's sliding law does not apply), (n,) bool."""
    counts = np.asarray(counts)
    change = np.flatnonzero(np.diff(counts) != 0) + 1
    starts = np.r_[0, change]
    ends = np.r_[change, len(counts)]
    stuck = np.zeros(len(counts), dtype=bool)
    for a, b in zip(starts, ends):
        if b - a >= min_samples:
            stuck[a:b] = True
    return stuck


def _widened(mask: NDArray, half: int) -> NDArray:
    """``mask`` with every true sample spread ``half`` samples either side."""
    if half <= 0 or not mask.any():
        return mask
    kernel_ = np.ones(2 * half + 1)
    return np.convolve(mask.astype(float), kernel_, mode='same') > 0.0


def fit_base_parameters(record, robot: RobotParams, program: ExcitationProgram,
                        window_s: float = SMOOTH_WINDOW_S, order: int = SMOOTH_ORDER
                        ) -> BaseFit:
    """:func:`least_squares_fit` with ``window_s``, its standard deviations widened by
    how far the fit moves when the window changes (half the spread of the fits over
    :data:`SENSITIVITY_WINDOWS` times it, added in quadrature): the residual alone gives
    the noise's share, and on records of this arm it was up to ten times smaller than
    the error left by the filter and the friction near reversals, so the true parameters
    fell up to 9.6 of those deviations away; with the filter's share, within three."""
    fit = least_squares_fit(record, robot, program, window_s, order)
    thetas = np.array([fit.theta] + [least_squares_fit(record, robot, program,
                                                       factor * window_s, order).theta
                                     for factor in SENSITIVITY_WINDOWS])
    filter_std = 0.5 * (thetas.max(axis=0) - thetas.min(axis=0))
    return replace(fit, std=np.hypot(fit.std, filter_std), noise_std=fit.std,
                   filter_std=filter_std)


def least_squares_fit(record, robot: RobotParams, program: ExcitationProgram,
                      window_s: float = SMOOTH_WINDOW_S, order: int = SMOOTH_ORDER
                      ) -> BaseFit:
    """Least squares of the base parameters from a record of ``program`` after its fade.

    The angles are smoothed and differentiated by a local polynomial (Savitzky-Golay,
    ``order`` over ``window_s``) on the control period's grid, and the voltages filtered
    by the same filter (Gautier's parallel filtering: both sides of ``tau = Y theta`` see
    the same delay and band); the torques come from the voltages through the motor line
    less ``robot``'s friction (eq. 42, the identified one). Left out, per joint: samples
    slower than :data:`SLOW_RAD_S`, a window around each run of one encoder count held
    :data:`STUCK_S` or longer (static friction, not eq. 42, holds the joint there: a
    global fit on the period's harmonics smeared those runs into its derivatives and
    took the inertias 20-170 % off on a device's stick-slip), and a window around gaps
    in the record (samples lost on the way). Rows every :data:`ROW_STRIDE_S`, so that
    neighbouring rows are not the same filtered sample again. The standard deviations
    come from the residual (Gautier's weighted least squares with one weight): the
    noise's share only (:func:`fit_base_parameters` adds the filter's)."""
    from scipy.signal import savgol_filter
    t_all = np.asarray(record.time, dtype=float)
    keep = t_all >= program.fade_s
    t = t_all[keep]
    q_meas = np.asarray(record.position, dtype=float)[keep]
    volts_meas = np.asarray(record.voltage, dtype=float)[keep]
    dt = program.dt
    grid = t[0] + dt * np.arange(int(round((t[-1] - t[0]) / dt)) + 1)
    # a sample's row: the newest at or before each grid time (a voltage holds until the
    # next command); angles interpolated across a gap, which the gap mask then drops
    at = np.clip(np.searchsorted(t, grid + 0.5 * dt) - 1, 0, len(t) - 1)
    q_grid = np.column_stack([np.interp(grid, t, q_meas[:, j]) for j in (0, 1)])
    volts = volts_meas[at]
    window = 2 * int(round(0.5 * window_s / dt)) + 1
    half = window // 2
    q = savgol_filter(q_grid, window, order, axis=0)
    qd = savgol_filter(q_grid, window, order, deriv=1, delta=dt, axis=0)
    qdd = savgol_filter(q_grid, window, order, deriv=2, delta=dt, axis=0)
    volts = savgol_filter(volts, window, order, axis=0)
    gap = np.zeros(len(grid), dtype=bool)
    late = np.flatnonzero(np.diff(t) > 3.5 * dt)
    for k in late:
        gap[(grid > t[k]) & (grid < t[k + 1])] = True
    gap = _widened(gap, half)
    gap[:half] = gap[len(grid) - half:] = True            # the filter's ends
    motor = robot.motor
    per_count = robot.encoder.rad_per_count
    tau = np.empty_like(q)
    use = np.empty_like(q, dtype=bool)
    stuck_s = []
    for j, friction in enumerate((robot.friction.joint1, robot.friction.joint2)):
        tau[:, j] = motor.torque_per_volt * (volts[:, j] - motor.back_emf_v_s_rad
                                             * qd[:, j]) - stribeck(qd[:, j], friction)
        stuck = stuck_rows(np.round(q_grid[:, j] / per_count),
                           int(round(STUCK_S / dt)))
        stuck_s.append(float(stuck.sum() * dt))
        use[:, j] = (np.abs(qd[:, j]) >= SLOW_RAD_S) & ~_widened(stuck, half) & ~gap
    stride = max(1, int(round(ROW_STRIDE_S / dt)))
    use[np.arange(len(grid)) % stride != 0] = False
    y = regressor(q, qd, qdd)
    ys, taus = y[use], tau[use]
    if len(taus) < 10 * len(BASE_FIELDS):
        raise ParameterError('record', len(taus), 'too few usable samples for the fit '
                             '(the joints stuck, or the record lost most of its samples)')
    rank = int(np.linalg.matrix_rank(ys))
    if rank < len(BASE_FIELDS):
        raise ParameterError('record', rank, f'the usable samples determine only {rank} of '
                             f'the {len(BASE_FIELDS)} base parameters (a joint stood still '
                             'or its samples were lost; excite both joints)')
    theta, *_ = np.linalg.lstsq(ys, taus, rcond=None)
    residual = taus - ys @ theta
    dof = max(1, len(taus) - 6)
    sigma2 = float(residual @ residual) / dof
    cov = sigma2 * np.linalg.inv(ys.T @ ys)
    arm = robot.arm
    ratio = float(theta[1] * arm.gravity_m_s2 / (arm.link1_length_m * theta[5]))
    return BaseFit(theta, np.sqrt(np.diag(cov)), math.sqrt(sigma2),
                   float(np.linalg.cond(ys * theta)), int(len(taus)), ratio, tuple(stuck_s))
