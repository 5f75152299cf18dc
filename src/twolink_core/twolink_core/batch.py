"""Compiled closed loop for many arms: the lockstep schedule of :mod:`twolink_core.simulation`.

:func:`simulate_batch` runs a list of :class:`~twolink_core.simulation.Scenario` (one per
arm; physics, gains and compensator may all differ per arm) through the same algorithm as
:class:`~twolink_core.simulation.LoopStep` - encoder, controller (PID with anti-windup,
friction compensator, feedforward), PWM bridge and the stick-slip plant - written as plain
scalar functions over arrays of the core's parameters and compiled with numba when it is
installed (``parallel``: one arm per thread, every core). Every operation is written in
the order the scalar classes evaluate it and numba is not given ``fastmath``, so the
compiled loop reproduces :func:`~twolink_core.simulation.simulate` - and through it the
node graph - bit for bit (tested). Without numba the same functions run as Python.

What is *not* duplicated here: parameter defaults and derived constants (read from the
core's config objects when a batch is packed), the reference trajectory and the inverse-dynamics
feedforward (evaluated once per distinct trajectory and controller model by the core's own
:class:`~twolink_core.trajectory.Trajectory` and :class:`~twolink_core.control.ArmController`;
the compiled loop evaluates the reference's position and velocity itself, mirrored from
:class:`~twolink_core.trajectory.Trajectory`, tested bit-equal like the rest).
The LuGre plant is not compiled: :func:`simulate_batch` refuses it, and the study runner
(:mod:`twolink_core.study`) sends those arms to :func:`~twolink_core.simulation.simulate`.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
from numpy.typing import NDArray

from twolink_core.control import ArmController
from twolink_core.control import MODES
from twolink_core.control import VELOCITY_SOURCES
from twolink_core.dynamics import ArmModel
from twolink_core.encoder import Encoder
from twolink_core.errors import ParameterError
from twolink_core.pid import ANTI_WINDUP
from twolink_core.simulation import Scenario
from twolink_core.timing import NS_PER_S
from twolink_core.trajectory import KINDS
from twolink_core.trajectory import Trajectory
from twolink_core.units import volts_per_count

try:                                   # numba is pinned in requirements.txt; optional here
    import numba
    HAVE_NUMBA = True
except ImportError:                    # pragma: no cover - exercised only without numba
    numba = None
    HAVE_NUMBA = False


def _jit(parallel: bool = False, inline: str = 'never') -> Callable:
    """numba.njit (cached, no fastmath: results stay bit-equal) or the plain function."""
    def wrap(func: Callable) -> Callable:
        if not HAVE_NUMBA:
            return func
        return numba.njit(cache=True, parallel=parallel, fastmath=False, inline=inline,
                          error_model='numpy')(func)
    return wrap


INLINE = 'always'
_prange = numba.prange if HAVE_NUMBA else range

# Column layout of the packed per-arm arrays (built by the _*_row functions below).
_PLANT_COLS = ('a', 'b', 'd', 'd22', 'g1', 'g2', 'k_tau', 'k_emf', 'v_stick')
_STRIBECK_COLS = ('fs_pos', 'fc_pos', 'fv_pos', 'vs_pos', 'fs_neg', 'fc_neg', 'fv_neg',
                  'vs_neg')
_GAIN_COLS = ('p', 'i', 'd', 'u_clamp_max', 'u_clamp_min', 'antiwindup', 'tracking_time')
_CTRL_COLS = ('mode', 'velocity_source', 'dead_zone', 'band', 'ctrl_volts_per_count',
              'rad_per_count', 'window_steps')
FRICTION_CODES = {'none': 0, 'stribeck': 1}


# ---------------------------------------------------------------------------------------
# Plant: plant.Plant's stribeck and free sub-steps, same operations in the same order.
# p = plant row (_PLANT_COLS), fr1/fr2 = joint friction rows (_STRIBECK_COLS).

@_jit(inline=INLINE)
def _bias(p, q1, q2, qd1, qd2, v1, v2):
    s2 = math.sin(q2)
    h = -p[1] * s2
    cor1 = h * qd2 * qd2 + 2.0 * h * qd1 * qd2
    cor2 = -h * qd1 * qd1
    g12 = p[5] * math.cos(q1 + q2)
    tm1 = p[6] * (v1 - p[7] * qd1)
    tm2 = p[6] * (v2 - p[7] * qd2)
    return tm1 - cor1 - p[4] * math.cos(q1) - g12, tm2 - cor2 - g12


@_jit(inline=INLINE)
def _accel(p, c2, rhs1, rhs2):
    """Plant._accel with cos(q2) passed in (numba's cos is an opaque call, never merged)."""
    m11 = p[0] + 2.0 * p[1] * c2
    m12 = p[2] + p[1] * c2
    m22 = p[3]
    det = m11 * m22 - m12 * m12
    return (m22 * rhs1 - m12 * rhs2) / det, (m11 * rhs2 - m12 * rhs1) / det


@_jit(inline=INLINE)
def _sliding(fr, v, side):
    if side > 0.0:
        fs, fc, fv, vs = fr[0], fr[1], fr[2], fr[3]
    else:
        fs, fc, fv, vs = fr[4], fr[5], fr[6], fr[7]
    return side * (fc + (fs - fc) * math.exp(-max(side * v, 0.0) / vs)) + fv * v


@_jit(inline=INLINE)
def _locked_accel(p, q2, rhs1, rhs2, f1, f2, lock1, lock2):
    if lock1 and lock2:
        return 0.0, 0.0, rhs1, rhs2
    if lock1:
        qdd2 = (rhs2 - f2) / p[3]
        return 0.0, qdd2, rhs1 - (p[2] + p[1] * math.cos(q2)) * qdd2, f2
    c2 = math.cos(q2)
    if lock2:
        qdd1 = (rhs1 - f1) / (p[0] + 2.0 * p[1] * c2)
        return qdd1, 0.0, f1, rhs2 - (p[2] + p[1] * c2) * qdd1
    qdd1, qdd2 = _accel(p, c2, rhs1 - f1, rhs2 - f2)
    return qdd1, qdd2, f1, f2


@_jit(inline=INLINE)
def _deriv(p, fr1, fr2, stribeck, v1, v2, lock1, lock2, side1, side2, q1, q2, w1, w2):
    if not stribeck:
        r1, r2 = _bias(p, q1, q2, w1, w2, v1, v2)
        return _accel(p, math.cos(q2), r1, r2)
    w1 = 0.0 if lock1 else w1
    w2 = 0.0 if lock2 else w2
    b1, b2 = _bias(p, q1, q2, w1, w2, v1, v2)
    f1 = 0.0 if lock1 else _sliding(fr1, w1, side1)
    f2 = 0.0 if lock2 else _sliding(fr2, w2, side2)
    a1, a2, _, _ = _locked_accel(p, q2, b1, b2, f1, f2, lock1, lock2)
    return a1, a2


@_jit(inline=INLINE)
def _rk4(p, fr1, fr2, stribeck, v1, v2, lock1, lock2, side1, side2, h, q1, q2, w1, w2,
         have_first, a1, a2):
    """Plant._rk4; ``have_first``: (a1, a2) is already the derivative at the start."""
    if not have_first:
        a1, a2 = _deriv(p, fr1, fr2, stribeck, v1, v2, lock1, lock2, side1, side2,
                        q1, q2, w1, w2)
    b1, b2 = _deriv(p, fr1, fr2, stribeck, v1, v2, lock1, lock2, side1, side2,
                    q1 + 0.5 * h * w1, q2 + 0.5 * h * w2, w1 + 0.5 * h * a1, w2 + 0.5 * h * a2)
    k2q1, k2q2 = w1 + 0.5 * h * a1, w2 + 0.5 * h * a2
    c1, c2 = _deriv(p, fr1, fr2, stribeck, v1, v2, lock1, lock2, side1, side2,
                    q1 + 0.5 * h * k2q1, q2 + 0.5 * h * k2q2,
                    w1 + 0.5 * h * b1, w2 + 0.5 * h * b2)
    k3q1, k3q2 = w1 + 0.5 * h * b1, w2 + 0.5 * h * b2
    d1, d2 = _deriv(p, fr1, fr2, stribeck, v1, v2, lock1, lock2, side1, side2,
                    q1 + h * k3q1, q2 + h * k3q2, w1 + h * c1, w2 + h * c2)
    k4q1, k4q2 = w1 + h * c1, w2 + h * c2
    s = h / 6.0
    nq1 = q1 + s * (w1 + 2.0 * k2q1 + 2.0 * k3q1 + k4q1)
    nq2 = q2 + s * (w2 + 2.0 * k2q2 + 2.0 * k3q2 + k4q2)
    nw1 = 0.0 if lock1 else w1 + s * (a1 + 2.0 * b1 + 2.0 * c1 + d1)
    nw2 = 0.0 if lock2 else w2 + s * (a2 + 2.0 * b2 + 2.0 * c2 + d2)
    return nq1, nq2, nw1, nw2


@_jit(inline=INLINE)
def _breakaway(fr, required, lock, side):
    """A locked joint whose holding friction exceeds Fs breaks away: (lock, side, broke)."""
    if not lock:
        return lock, side, False
    direction = 1.0 if required > 0.0 else -1.0
    fs = fr[0] if direction > 0.0 else fr[4]
    if abs(required) > fs:
        return False, direction, True
    return lock, side, False


@_jit(inline=INLINE)
def _plant_substep(p, fr1, fr2, stribeck, h, v1, v2, q1, q2, qd1, qd2):
    if not stribeck:
        return _rk4(p, fr1, fr2, False, v1, v2, False, False, 1.0, 1.0, h, q1, q2, qd1, qd2,
                    False, 0.0, 0.0)
    cand1 = abs(qd1) < p[8]
    cand2 = abs(qd2) < p[8]
    side1 = 1.0 if qd1 > 0.0 else -1.0
    side2 = 1.0 if qd2 > 0.0 else -1.0
    qw1 = 0.0 if cand1 else qd1
    qw2 = 0.0 if cand2 else qd2
    r1, r2 = _bias(p, q1, q2, qw1, qw2, v1, v2)
    lock1, lock2 = cand1, cand2
    for _ in range(2):                    # at most one break-away changes the other
        f1 = 0.0 if lock1 else _sliding(fr1, qw1, side1)
        f2 = 0.0 if lock2 else _sliding(fr2, qw2, side2)
        acc1, acc2, req1, req2 = _locked_accel(p, q2, r1, r2, f1, f2, lock1, lock2)
        lock1, side1, broke1 = _breakaway(fr1, req1, lock1, side1)
        lock2, side2, broke2 = _breakaway(fr2, req2, lock2, side2)
        if not (broke1 or broke2):
            break
    if lock1 and lock2:
        return q1, q2, 0.0, 0.0       # both stuck: RK4 would add exactly 0 (Plant: same)
    if lock1:
        qd1 = 0.0
    if lock2:
        qd2 = 0.0
    # Without a break-away the last check evaluated exactly RK4's first derivative (same
    # state, velocities, sides and locks): reuse it (identical bits, one evaluation saved).
    reuse = lock1 == cand1 and lock2 == cand2
    q1, q2, qd1, qd2 = _rk4(p, fr1, fr2, True, v1, v2, lock1, lock2, side1, side2, h,
                            q1, q2, qd1, qd2, reuse, acc1, acc2)
    if not lock1 and qd1 * side1 < 0.0:
        qd1 = 0.0
    if not lock2 and qd2 * side2 < 0.0:
        qd2 = 0.0
    return q1, q2, qd1, qd2


# ---------------------------------------------------------------------------------------
# Controller: pid.Pid.update, CompensatorConfig.voltage and friction.stribeck_scalar.

@_jit(inline=INLINE)
def _stribeck_scalar(v, c):
    if v > 0.0:
        return c[1] + (c[0] - c[1]) * math.exp(-v / c[3]) + c[2] * v
    if v < 0.0:
        return -(c[5] + (c[4] - c[5]) * math.exp(v / c[7])) + c[6] * v
    return 0.0


@_jit(inline=INLINE)
def _compensator(c, source, dead_zone, band, v_measured, v_desired, error):
    if source == 0 and abs(v_measured) > dead_zone:
        return _stribeck_scalar(v_measured, c)
    if source != 0 and abs(v_desired) > dead_zone:
        return _stribeck_scalar(v_desired, c)
    if source == 2 and error != 0.0:
        x = error / band
        x = x if x < 1.0 else 1.0
        ramp = x if x > -1.0 else -1.0
        return ramp * (c[1] if ramp > 0.0 else c[5])
    return 0.0


@_jit(inline=INLINE)
def _clamp(x, lo, hi):
    """Python's ``min(hi, max(lo, x))`` exactly (first argument wins ties)."""
    y = x if x > lo else lo
    return y if y < hi else hi


@_jit(inline=INLINE)
def _pid(g, i_term, error, dt, error_dot, offset):
    """One :meth:`Pid.update`; returns (PID output, new integral term)."""
    i_candidate = i_term + g[1] * error * dt
    p = g[0] * error
    d = g[2] * error_dot
    lo, hi = g[4] - offset, g[3] - offset
    unsat = p + i_candidate + d
    out = _clamp(unsat, lo, hi)
    if g[5] == 2.0:
        if out != unsat and error * unsat > 0.0:
            i_candidate = i_term
            unsat = p + i_candidate + d
            out = _clamp(unsat, lo, hi)
    elif g[5] == 1.0:
        tt = g[6]
        if math.isfinite(tt):
            i_candidate += dt * (out - unsat) / tt
    return out, _clamp(i_candidate, g[4] - g[3], g[3] - g[4])


# ---------------------------------------------------------------------------------------
# Reference: trajectory.Trajectory position and velocity (the acceleration only feeds the
# feedforward, whose table the core's ArmController computes). t row: _TRAJ_COLS.

@_jit(inline=INLINE)
def _quintic(tau):
    if tau <= 0.0:
        return 0.0, 0.0
    if tau >= 1.0:
        return 1.0, 0.0
    t2 = tau * tau
    return (t2 * tau * (10.0 - 15.0 * tau + 6.0 * t2),
            30.0 * t2 * (1.0 - 2.0 * tau + t2))


@_jit(inline=INLINE)
def _reference(tr, j, t):
    """(position, velocity) of joint j (0, 1) at time t: Trajectory._joint."""
    kind, start, duration = tr[0], tr[1], tr[2]
    base = 3 + 6 * j
    initial, target, amplitude = tr[base], tr[base + 1], tr[base + 2]
    frequency, offset, phase = tr[base + 3], tr[base + 4], tr[base + 5]
    if kind == 0.0:
        return (target if t >= start else initial), 0.0
    if kind == 1.0:
        w = 2.0 * math.pi * frequency
        arg = w * t + phase
        return offset + amplitude * math.sin(arg), amplitude * w * math.cos(arg)
    span = target - initial
    s, ds = _quintic((t - start) / duration)
    return initial + span * s, span * ds / duration


# ---------------------------------------------------------------------------------------
# One arm through the whole run (LoopStep.advance, n_steps times).

@_jit()
def _run_arm(p, fr1, fr2, stribeck, substeps, dt, ctrl, gains1, gains2, comp1, comp2,
             ctrl_dt, control_divisor, traj, traj_divisor, period_ns, n_steps, ff, q_init,
             plant_pwm_max, plant_supply, record_every, final_from, rec_q, rec_ref, rec_v,
             metrics):
    mode = int(ctrl[0])
    source = int(ctrl[1])
    dead_zone, band, vpc = ctrl[2], ctrl[3], ctrl[4]
    rpc = ctrl[5]
    window = int(ctrl[6])
    hist1 = np.zeros(window + 1)
    hist2 = np.zeros(window + 1)
    q1, q2 = q_init[0], q_init[1]
    qd1 = qd2 = 0.0
    i1 = i2 = 0.0
    volt1 = volt2 = 0.0
    h = dt / substeps
    limit = float(plant_pwm_max)
    sq1 = sq2 = 0.0
    max1 = max2 = 0.0
    fin1 = fin2 = 0.0
    sat1 = sat2 = 0.0
    last1, last2 = q1, q2
    n_control = 0
    slot = -1                       # ring buffer of the last window + 1 counts
    n_hist = 0
    to_control = 0                  # counters instead of k % divisor (integer division)
    to_traj = 0
    rp1 = rp2 = rv1 = rv2 = 0.0
    to_record = 0
    r = 0
    for k in range(n_steps):
        # 1-2: the encoder samples the state at t_k
        c1 = float(math.floor(q1 / rpc))
        c2 = float(math.floor(q2 / rpc))
        slot = slot + 1 if slot < window else 0
        hist1[slot] = c1
        hist2[slot] = c2
        if n_hist < window + 1:
            n_hist += 1
            oldest = 0
        else:
            oldest = slot + 1 if slot < window else 0
        span = (n_hist - 1) * dt
        if span > 0.0:
            vel1 = (c1 - hist1[oldest]) * rpc / span
            vel2 = (c2 - hist2[oldest]) * rpc / span
        else:
            vel1 = vel2 = 0.0
        enc1, enc2 = c1 * rpc, c2 * rpc
        # 3: the reference held since the last trajectory step
        if to_traj == 0:
            to_traj = traj_divisor
            t = float(k * period_ns) / 1.0e9        # = timing.stamp_ns(k) / NS_PER_S
            rp1, rv1 = _reference(traj, 0, t)
            rp2, rv2 = _reference(traj, 1, t)
        to_traj -= 1
        # 4-5: controller and bridge
        if to_control == 0:
            to_control = control_divisor
            n_control += 1
            e1, e2 = rp1 - enc1, rp2 - enc2
            f1 = f2 = 0.0
            if mode != 0:
                f1 = _compensator(comp1, source, dead_zone, band, vel1, rv1, e1)
                f2 = _compensator(comp2, source, dead_zone, band, vel2, rv2, e2)
            off1 = f1 + ff[k, 0]
            off2 = f2 + ff[k, 1]
            u1, i1 = _pid(gains1, i1, e1, ctrl_dt, rv1 - vel1, off1)
            u2, i2 = _pid(gains2, i2, e2, ctrl_dt, rv2 - vel2, off2)
            cmd1 = _clamp(u1 + off1, gains1[4], gains1[3])
            cmd2 = _clamp(u2 + off2, gains2[4], gains2[3])
            pwm1, pwm2 = cmd1 / vpc, cmd2 / vpc
            x1 = _clamp(pwm1, -limit, limit)
            x2 = _clamp(pwm2, -limit, limit)
            duty1 = math.copysign(math.floor(abs(x1) + 0.5), x1) + 0.0
            duty2 = math.copysign(math.floor(abs(x2) + 0.5), x2) + 0.0
            volt1 = duty1 * plant_supply / plant_pwm_max
            volt2 = duty2 * plant_supply / plant_pwm_max
            if abs(duty1) >= limit:
                sat1 += 1.0
            if abs(duty2) >= limit:
                sat2 += 1.0
        # metrics and recording of row k (state at t_k, command after)
        err1, err2 = abs(rp1 - q1), abs(rp2 - q2)
        sq1 += err1 * err1
        sq2 += err2 * err2
        max1 = err1 if err1 > max1 else max1
        max2 = err2 if err2 > max2 else max2
        if k >= final_from:
            fin1 += err1
            fin2 += err2
        to_control -= 1
        if to_record == 0:
            to_record = record_every
            rec_q[r, 0], rec_q[r, 1] = q1, q2
            rec_ref[r, 0], rec_ref[r, 1] = rp1, rp2
            rec_v[r, 0], rec_v[r, 1] = volt1, volt2
            r += 1
        to_record -= 1
        last1, last2 = q1, q2
        # 6: the plant integrates t_k -> t_k+1 with the held voltages
        for _ in range(substeps):
            q1, q2, qd1, qd2 = _plant_substep(p, fr1, fr2, stribeck, h, volt1, volt2,
                                              q1, q2, qd1, qd2)
    n_final = max(1, n_steps - final_from)
    metrics[0], metrics[1] = math.sqrt(sq1 / n_steps), math.sqrt(sq2 / n_steps)
    metrics[2], metrics[3] = max1, max2
    metrics[4], metrics[5] = fin1 / n_final, fin2 / n_final
    metrics[6], metrics[7] = sat1 / max(1, n_control), sat2 / max(1, n_control)
    metrics[8], metrics[9] = last1, last2


@_jit(parallel=True)
def _run_batch(plant, fric, stribeck, substeps, dt, ctrl, gains, comp, ctrl_dt,
               control_divisor, traj, traj_divisor, period_ns, n_steps, ffs, ff_index,
               q_init, plant_drv, record_every, final_from, rec_q, rec_ref, rec_v, metrics):
    for a in _prange(plant.shape[0]):
        _run_arm(plant[a], fric[a, 0], fric[a, 1], stribeck, substeps, dt, ctrl[a],
                 gains[a, 0], gains[a, 1], comp[a, 0], comp[a, 1], ctrl_dt,
                 control_divisor, traj[a], traj_divisor, period_ns, n_steps,
                 ffs[ff_index[a]], q_init[a],
                 plant_drv[a, 0], plant_drv[a, 1], record_every, final_from,
                 rec_q[a], rec_ref[a], rec_v[a], metrics[a])


# ---------------------------------------------------------------------------------------
# Packing the core's config objects into arrays, and the public entry point.

@dataclass
class BatchResult:
    """Per-arm figures and recorded signals of one batch (python-control style names).

    Metrics have shape (n_arms, 2) (one column per joint): ``rmse_rad`` and
    ``max_error_rad`` of the true angle against the reference over the run,
    ``final_error_rad`` the mean absolute error over the final window,
    ``saturation_fraction`` the share of control samples at full PWM,
    ``final_position_rad`` the angles at the last sample (t = duration - dt). Signals have
    shape (n_arms, n_records, 2), sampled every ``record_period_s``.
    """

    time: NDArray
    position: NDArray
    reference: NDArray
    voltage: NDArray
    rmse_rad: NDArray
    max_error_rad: NDArray
    final_error_rad: NDArray
    saturation_fraction: NDArray
    final_position_rad: NDArray
    duration_s: float
    wall_s: float

    @property
    def n_arms(self) -> int:
        """Number of arms simulated."""
        return int(self.rmse_rad.shape[0])

    @property
    def arm_seconds_per_s(self) -> float:
        """Simulated arm-seconds per wall-clock second."""
        return self.n_arms * self.duration_s / self.wall_s if self.wall_s > 0 else math.inf


def _plant_row(robot) -> list[float]:
    m = ArmModel.from_params(robot.arm, robot.motor)
    # the same expressions as Plant.__init__ (so the constants are bit-equal)
    a = m.m1 * m.lg1 ** 2 + m.I1 + m.m2 * (m.l1 ** 2 + m.lg2 ** 2) + m.I2 + m.armature1
    d = m.m2 * m.lg2 ** 2 + m.I2
    return [a, m.m2 * m.l1 * m.lg2, d, d + m.armature2, (m.m1 * m.lg1 + m.m2 * m.l1) * m.g,
            m.m2 * m.lg2 * m.g, robot.motor.torque_per_volt, robot.motor.back_emf_v_s_rad,
            robot.friction.stick_velocity_rad_s]


def _traj_row(traj) -> list[float]:
    row = [float(KINDS.index(traj.kind)), traj.start_time_s, traj.duration_s]
    for j in (traj.joint1, traj.joint2):
        row += [j.initial_rad, j.target_rad, j.amplitude_rad, j.frequency_hz, j.offset_rad,
                j.phase_rad]
    return row


def _curve_row(curve) -> list[float]:
    return [float(getattr(curve, name)) for name in _STRIBECK_COLS]


def _gain_row(g) -> list[float]:
    return [g.p, g.i, g.d, g.u_clamp_max, g.u_clamp_min,
            float(ANTI_WINDUP.index(g.antiwindup_strategy)), g.tracking_time_s]


def reference_table(scenario: Scenario) -> NDArray:
    """Held reference (q1, q2, qd1, qd2, qdd1, qdd2) at every plant step, from the core."""
    timing = scenario.timing
    n = scenario.n_steps
    traj = Trajectory(scenario.trajectory)
    out = np.zeros((n, 6))
    sample = traj.sample(0.0)
    for k in range(n):
        if timing.is_trajectory_step(k):
            sample = traj.sample(timing.stamp_ns(k) / NS_PER_S)
        out[k] = sample.position + sample.velocity + sample.acceleration
    return out


def feedforward_table(scenario: Scenario, ref: NDArray) -> NDArray:
    """Feedforward volts at every control step, by the core's ArmController (else 0).

    ``ref`` is :func:`reference_table` (the feedforward needs the reference acceleration).
    """
    cfg = scenario.controller
    out = np.zeros((ref.shape[0], 2))
    if cfg.mode != 'pid_friction_feedforward' or cfg.feedforward_gain <= 0.0:
        return out
    ctrl = ArmController(cfg, scenario.believed_robot, scenario.timing.control_period_s)
    k = cfg.feedforward_gain / scenario.believed_robot.motor.torque_per_volt
    for step in range(0, ref.shape[0], scenario.timing.control_divisor):
        row = ref[step]
        tau = ctrl.feedforward_torque((row[0], row[1]), (row[2], row[3]), (row[4], row[5]))
        out[step] = (k * tau[0], k * tau[1])
    return out


def _batch_key(scenario: Scenario) -> tuple:
    """What every arm of one compiled batch must share."""
    return (scenario.timing.plant_period_ns, scenario.timing.control_divisor,
            scenario.n_steps, scenario.plant.substeps, scenario.robot.friction.model)


def compatible(scenario: Scenario) -> bool:
    """Whether :func:`simulate_batch` can run this scenario (not LuGre)."""
    return scenario.robot.friction.model in FRICTION_CODES


def warm_up() -> float:
    """Compile the kernel (or load it from numba's cache) now; returns the seconds taken."""
    start = time.perf_counter()
    simulate_batch([Scenario(duration_s=0.002)])
    return time.perf_counter() - start


def simulate_batch(scenarios: Sequence[Scenario], record_period_s: float | None = None,
                   final_window_s: float = 0.5, threads: int | None = None,
                   tables: dict | None = None) -> BatchResult:
    """Run every scenario as one arm of a compiled, parallel batch.

    All arms must share rates, duration, sub-steps and friction model (else a
    ParameterError names the field); anything else may differ. ``record_period_s``
    (default: every plant step) must be a whole number of plant steps. ``tables``: a
    dict kept by the caller across calls, so reference and feedforward tables of
    repeated trajectories and models are computed once.
    """
    if not scenarios:
        raise ParameterError('scenarios', [], 'need at least one arm')
    first = scenarios[0]
    key = _batch_key(first)
    names = ('timing.plant_rate_hz', 'timing.control_rate_hz', 'duration_s',
             'plant.substeps', 'robot.friction.model')
    for scen in scenarios:
        for name, mine, theirs in zip(names, _batch_key(scen), key):
            if mine != theirs:
                raise ParameterError(name, mine, f'must be equal in a batch ({theirs})')
    if not compatible(first):
        raise ParameterError('robot.friction.model', first.robot.friction.model,
                             'the compiled batch runs stribeck and none; use simulate()')
    timing = first.timing
    dt = timing.plant_period_s
    n_steps = first.n_steps
    every = 1 if record_period_s is None else int(round(record_period_s / dt))
    if every < 1 or abs(every * dt - (record_period_s or dt)) > 1e-9:
        raise ParameterError('record_period_s', record_period_s,
                             f'must be a positive multiple of the plant step {dt}')
    n_rec = (n_steps + every - 1) // every
    final_from = max(0, n_steps - int(round(final_window_s / dt)))

    tables = {} if tables is None else tables
    ffs, ff_of = [np.zeros((n_steps, 2))], {}          # table 0: no feedforward
    ff_index = np.zeros(len(scenarios), dtype=np.int64)
    for a, scen in enumerate(scenarios):
        cfg = scen.controller
        if cfg.mode != 'pid_friction_feedforward' or cfg.feedforward_gain <= 0.0:
            continue
        fkey = ('ff', scen.trajectory, key, cfg.feedforward_gain, scen.believed_robot.arm,
                scen.believed_robot.motor)
        if fkey not in tables:
            tables[fkey] = feedforward_table(scen, reference_table(scen))
        if fkey not in ff_of:
            ff_of[fkey] = len(ffs)
            ffs.append(tables[fkey])
        ff_index[a] = ff_of[fkey]
    plant = np.array([_plant_row(s.robot) for s in scenarios])
    fric = np.array([[_curve_row(s.robot.friction.joint1), _curve_row(s.robot.friction.joint2)]
                     for s in scenarios])
    ctrl = np.array([_ctrl_row(s) for s in scenarios])
    gains = np.array([[_gain_row(s.controller.joint1), _gain_row(s.controller.joint2)]
                      for s in scenarios])
    comp = np.array([[_curve_row(s.controller.compensator.joint1),
                      _curve_row(s.controller.compensator.joint2)] for s in scenarios])
    q_init = np.array([s.plant.initial_position_rad for s in scenarios], dtype=float)
    plant_drv = np.array([[s.robot.driver.pwm_max_counts, s.robot.driver.supply_voltage_v]
                          for s in scenarios], dtype=float)
    n = len(scenarios)
    rec_q = np.zeros((n, n_rec, 2))
    rec_ref = np.zeros((n, n_rec, 2))
    rec_v = np.zeros((n, n_rec, 2))
    metrics = np.zeros((n, 10))
    if HAVE_NUMBA and threads is not None:
        numba.set_num_threads(max(1, min(int(threads), numba.config.NUMBA_NUM_THREADS)))
    start = time.perf_counter()
    _run_batch(plant, fric, FRICTION_CODES[first.robot.friction.model] == 1,
               first.plant.substeps, dt, ctrl, gains, comp, timing.control_period_s,
               timing.control_divisor, np.array([_traj_row(s.trajectory) for s in scenarios]),
               timing.trajectory_divisor, timing.plant_period_ns, n_steps, np.stack(ffs),
               ff_index, q_init, plant_drv, every, final_from, rec_q, rec_ref, rec_v, metrics)
    wall = time.perf_counter() - start
    return BatchResult(
        time=np.arange(n_rec) * every * timing.plant_period_ns / NS_PER_S,
        position=rec_q, reference=rec_ref, voltage=rec_v,
        rmse_rad=metrics[:, 0:2], max_error_rad=metrics[:, 2:4],
        final_error_rad=metrics[:, 4:6], saturation_fraction=metrics[:, 6:8],
        final_position_rad=metrics[:, 8:10], duration_s=n_steps * dt, wall_s=wall)


def _ctrl_row(scenario: Scenario) -> list[float]:
    cfg = scenario.controller
    comp = cfg.compensator
    believed = scenario.believed_robot.driver
    encoder = Encoder(scenario.robot.encoder, scenario.timing.plant_period_s)  # validates
    return [float(MODES.index(cfg.mode)), float(VELOCITY_SOURCES.index(comp.velocity_source)),
            comp.dead_zone_rad_s, comp.standstill_error_band_rad,
            volts_per_count(believed.supply_voltage_v, believed.pwm_max_counts),
            encoder.params.rad_per_count, float(encoder.window_steps)]
