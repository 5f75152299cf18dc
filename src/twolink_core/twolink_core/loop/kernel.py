"""The closed loop's arithmetic, written once: plain scalar functions over rows of numbers.

Every formula of the loop lives here and nowhere else: the plant's stick-slip RK4 step
(eq. 15-24 with the motor line and eq. 42), the Stribeck map (eq. 42), the friction
compensator, the discrete PID (eq. 41) with anti-windup, the controller's command for one
joint, the inverse-dynamics feedforward, the reference trajectories, the encoder's
quantisation and velocity estimate, and the bridge's PWM duty. The scalar classes
(:class:`~twolink_core.model.plant.Plant`, :class:`~twolink_core.control.pid.Pid`,
:class:`~twolink_core.control.controller.ArmController`,
:class:`~twolink_core.control.trajectory.Trajectory`,
:class:`~twolink_core.model.encoder.Encoder`, :mod:`~twolink_core.model.motor`) call these
functions as plain Python; :mod:`twolink_core.sim.batch` calls them from :func:`run_arm`,
compiled by numba on first use (``register_jitable``: a function stays plain Python when
Python calls it and is compiled into any jitted caller; :func:`compile_kernel`). The node
graph, the offline loop and the batch are therefore bit-equal by construction (numba is not
given fastmath; the tests still check).

Over 500 lines on purpose, the one such module of the core: it is one algorithm, the loop,
and numba resolves a compiled function's callees in this module's namespace
(:func:`compile_kernel`), so the functions that compile together live together.

Parameters travel as rows (tuples in Python, arrays in the batch) whose fields are named
by the integer constants below; codes (control mode, velocity source, anti-windup,
trajectory kind) are named constants too, indices into :mod:`twolink_core.loop.codes` (the
kernel imports no other module of the core). The rows are built from the core's config
objects by the ``*_row`` functions here, the one place where a config becomes numbers,
and the plant row by :func:`twolink_core.model.dynamics.plant_row` (it needs the arm model).
"""
from __future__ import annotations

import importlib.util
import math

import numpy as np

from twolink_core.loop.codes import ANTI_WINDUP
from twolink_core.loop.codes import MODES
from twolink_core.loop.codes import TRAJECTORY_KINDS
from twolink_core.loop.codes import VELOCITY_SOURCES
from twolink_core.loop.codes import law_mode

# numba is pinned in the requirements and optional here; it is imported only when a
# compiled function is first called (:func:`compile_kernel`): the nodes call the plain
# Python functions and never pay numba's import (0.3 s of CPU at every process start).
HAVE_NUMBA = importlib.util.find_spec('numba') is not None
numba = None                          #: the numba module, once compile_kernel() ran
_JITABLE: list = []                   # plain functions that compiled callers may call
_COMPILED: dict = {}                  # name -> (function, njit options), in source order


def jitable(func):
    """Plain Python when called from Python; compiled into any jitted caller (numba's
    ``register_jitable``, applied by :func:`compile_kernel`: LLVM inlines it there)."""
    _JITABLE.append(func)
    return func


class _Compiled:
    """A function numba compiles on its first call (with every other one of this module:
    :func:`compile_kernel`); plain Python without numba."""

    def __init__(self, func) -> None:
        self.py_func = func
        self.__doc__, self.__name__ = func.__doc__, func.__name__

    def __call__(self, *args):
        return compile_kernel()[self.__name__](*args)


def _njit(**options):
    def wrap(func):
        _COMPILED[func.__name__] = (func, options)
        return _Compiled(func)
    return wrap


def compile_kernel() -> dict:
    """Import numba, register the jitable functions and put the compiled functions in
    this module's namespace (numba resolves a compiled caller's callees there when it
    first compiles it, from its on-disk cache when it can); once. Returns {name:
    callable}: the compiled functions, or the plain ones without numba."""
    module = globals()
    if module.get('_kernel_done') is not None:
        return module['_kernel_done']
    done = {}
    if HAVE_NUMBA:
        import numba as numba_module
        from numba.extending import register_jitable
        module['numba'] = numba_module
        module['prange'] = numba_module.prange
        for func in _JITABLE:
            register_jitable(func)
        for name, (func, options) in _COMPILED.items():
            module[name] = done[name] = numba_module.njit(
                cache=True, fastmath=False, error_model='numpy', **options)(func)
    else:
        for name, (func, _) in _COMPILED.items():
            module[name] = done[name] = func
    module['_kernel_done'] = done
    return done


# -- row layouts ---------------------------------------------------------------------------
#: Plant row: lumped inertias and gravity terms of eq. (19)-(24) (rotor armature included),
#: the motor line and the stick threshold.
PLANT_FIELDS = ('a', 'b', 'd', 'd22', 'g1', 'g2', 'k_tau', 'k_emf', 'v_stick')
P_A, P_B, P_D, P_D22, P_G1, P_G2, P_K_TAU, P_K_EMF, P_V_STICK = range(len(PLANT_FIELDS))
#: Eq. (42) row, per direction (friction in the plant's N·m, or volts in the compensator).
STRIBECK_FIELDS = ('fs_pos', 'fc_pos', 'fv_pos', 'vs_pos', 'fs_neg', 'fc_neg', 'fv_neg',
                   'vs_neg')
FS_POS, FC_POS, FV_POS, VS_POS, FS_NEG, FC_NEG, FV_NEG, VS_NEG = range(len(STRIBECK_FIELDS))
#: PID gains row.
GAIN_FIELDS = ('p', 'i', 'd', 'u_clamp_max', 'u_clamp_min', 'antiwindup', 'tracking_time')
G_P, G_I, G_D, G_U_MAX, G_U_MIN, G_ANTIWINDUP, G_TRACKING_TIME = range(len(GAIN_FIELDS))
#: Anti-windup codes (the order of :data:`twolink_core.loop.codes.ANTI_WINDUP`).
ANTIWINDUP_NONE, ANTIWINDUP_BACK_CALCULATION, ANTIWINDUP_CONDITIONAL = 0, 1, 2
#: Controller modes (the order of :data:`twolink_core.loop.codes.MODES`).
MODE_PID, MODE_PID_FRICTION, MODE_PID_FRICTION_FEEDFORWARD = 0, 1, 2
#: Compensator velocity sources (the order of :data:`twolink_core.loop.codes.VELOCITY_SOURCES`).
SOURCE_MEASURED, SOURCE_DESIRED, SOURCE_HYBRID = 0, 1, 2
#: Trajectory row: kind, start, duration, then per joint initial, target, amplitude,
#: frequency, offset, phase.
TRAJECTORY_FIELDS = ('kind', 'start_time', 'duration')
JOINT_TRAJECTORY_FIELDS = ('initial', 'target', 'amplitude', 'frequency', 'offset', 'phase')
T_KIND, T_START, T_DURATION = range(3)
T_INITIAL, T_TARGET, T_AMPLITUDE, T_FREQUENCY, T_OFFSET, T_PHASE = range(6)
T_JOINT = len(JOINT_TRAJECTORY_FIELDS)
#: Trajectory kinds (the order of :data:`twolink_core.loop.codes.TRAJECTORY_KINDS`).
KIND_STEP, KIND_SINUSOID, KIND_MOVE = 0, 1, 2
#: Controller row: what the controller of one arm is, besides its gains and curves.
CONTROL_FIELDS = ('mode', 'velocity_source', 'dead_zone', 'band', 'volts_per_count',
                  'feedforward_per_nm')
C_MODE, C_SOURCE, C_DEAD_ZONE, C_BAND, C_VOLTS_PER_COUNT, C_FF_PER_NM = range(
    len(CONTROL_FIELDS))


# -- rows from the core's config objects ---------------------------------------------------

def stribeck_row(curve) -> tuple:
    """The eq. (42) row of a :class:`~twolink_core.model.params.StribeckParams`."""
    return tuple(float(getattr(curve, name)) for name in STRIBECK_FIELDS)


def gain_row(gains) -> tuple:
    """The gains row of a :class:`~twolink_core.control.pid.PidGains`."""
    return (gains.p, gains.i, gains.d, gains.u_clamp_max, gains.u_clamp_min,
            float(ANTI_WINDUP.index(gains.antiwindup_strategy)), gains.tracking_time_s)


def trajectory_row(traj) -> tuple:
    """The trajectory row of a :class:`~twolink_core.control.trajectory.TrajectoryConfig`."""
    row = [float(TRAJECTORY_KINDS.index(traj.kind)), traj.start_time_s, traj.duration_s]
    for j in (traj.joint1, traj.joint2):
        row += [j.initial_rad, j.target_rad, j.amplitude_rad, j.frequency_hz, j.offset_rad,
                j.phase_rad]
    return tuple(row)


def control_row(config, robot) -> tuple:
    """The controller row of a :class:`~twolink_core.control.controller.ControllerConfig` with the
    controller's model of the robot (bridge scale, motor for the feedforward)."""
    comp = config.compensator
    mode = MODES.index(law_mode(config.mode))
    ff = config.feedforward_gain / robot.motor.torque_per_volt \
        if mode == MODE_PID_FRICTION_FEEDFORWARD else 0.0
    return (float(mode), float(VELOCITY_SOURCES.index(comp.velocity_source)),
            comp.dead_zone_rad_s, comp.standstill_error_band_rad,
            robot.driver.supply_voltage_v / robot.driver.pwm_max_counts, ff)


# -- plant: eq. (15)-(24), the motor line and eq. (42) with a stick-slip constraint ---------

@jitable
def bias(p, q1, q2, qd1, qd2, v1, v2):
    """rhs = motor torque - Coriolis - gravity, per joint (friction not included)."""
    s2 = math.sin(q2)
    h = -p[P_B] * s2
    cor1 = h * qd2 * qd2 + 2.0 * h * qd1 * qd2
    cor2 = -h * qd1 * qd1
    g12 = p[P_G2] * math.cos(q1 + q2)
    tm1 = p[P_K_TAU] * (v1 - p[P_K_EMF] * qd1)
    tm2 = p[P_K_TAU] * (v2 - p[P_K_EMF] * qd2)
    return tm1 - cor1 - p[P_G1] * math.cos(q1) - g12, tm2 - cor2 - g12


@jitable
def accel(p, c2, rhs1, rhs2):
    """Solve M(q) qdd = rhs for both joints free (``c2`` = cos q2)."""
    m11 = p[P_A] + 2.0 * p[P_B] * c2
    m12 = p[P_D] + p[P_B] * c2
    m22 = p[P_D22]
    det = m11 * m22 - m12 * m12
    return (m22 * rhs1 - m12 * rhs2) / det, (m11 * rhs2 - m12 * rhs1) / det


@jitable
def stribeck_magnitude(v, c):
    """The Stribeck curve ``g(v) = Fc + (Fs - Fc) exp(-|v|/vs)`` of eq. (42) for the side of
    v (v = 0 counts as positive)."""
    if v >= 0.0:
        return c[FC_POS] + (c[FS_POS] - c[FC_POS]) * math.exp(-v / c[VS_POS])
    return c[FC_NEG] + (c[FS_NEG] - c[FC_NEG]) * math.exp(v / c[VS_NEG])


@jitable
def stribeck(v, c):
    """Eq. (42): ``g(v) sign(v) + Fv v`` per direction; 0 at v = 0 (there static friction
    is set-valued: the plant resolves it as a constraint)."""
    if v > 0.0:
        return stribeck_magnitude(v, c) + c[FV_POS] * v
    if v < 0.0:
        return -stribeck_magnitude(v, c) + c[FV_NEG] * v
    return 0.0


@jitable
def sliding(c, v, side):
    """Eq. (42) on a frozen sliding side (``side`` = +/-1), continuous through v = 0; the
    Stribeck exponent is clamped at 0 while v is on the other side (a reversing RK4
    stage), so friction never exceeds Fs there (it used to grow as exp(|v| / vs))."""
    if side > 0.0:
        fs, fc, fv, vs = c[FS_POS], c[FC_POS], c[FV_POS], c[VS_POS]
    else:
        fs, fc, fv, vs = c[FS_NEG], c[FC_NEG], c[FV_NEG], c[VS_NEG]
    return side * (fc + (fs - fc) * math.exp(-max(side * v, 0.0) / vs)) + fv * v


@jitable
def locked_accel(p, q2, rhs1, rhs2, f1, f2, lock1, lock2):
    """Accelerations with the locked joints held, and the friction that holds them."""
    if lock1 and lock2:
        return 0.0, 0.0, rhs1, rhs2
    if lock1:
        qdd2 = (rhs2 - f2) / p[P_D22]
        return 0.0, qdd2, rhs1 - (p[P_D] + p[P_B] * math.cos(q2)) * qdd2, f2
    c2 = math.cos(q2)
    if lock2:
        qdd1 = (rhs1 - f1) / (p[P_A] + 2.0 * p[P_B] * c2)
        return qdd1, 0.0, f1, rhs2 - (p[P_D] + p[P_B] * c2) * qdd1
    qdd1, qdd2 = accel(p, c2, rhs1 - f1, rhs2 - f2)
    return qdd1, qdd2, f1, f2


@jitable
def derivative(p, fr1, fr2, stribeck_on, v1, v2, lock1, lock2, side1, side2, q1, q2, w1, w2):
    """Joint accelerations at a state (friction on frozen sides, locked joints held)."""
    if not stribeck_on:
        r1, r2 = bias(p, q1, q2, w1, w2, v1, v2)
        return accel(p, math.cos(q2), r1, r2)
    w1 = 0.0 if lock1 else w1
    w2 = 0.0 if lock2 else w2
    b1, b2 = bias(p, q1, q2, w1, w2, v1, v2)
    f1 = 0.0 if lock1 else sliding(fr1, w1, side1)
    f2 = 0.0 if lock2 else sliding(fr2, w2, side2)
    a1, a2, _, _ = locked_accel(p, q2, b1, b2, f1, f2, lock1, lock2)
    return a1, a2


@jitable
def rk4(p, fr1, fr2, stribeck_on, v1, v2, lock1, lock2, side1, side2, h, q1, q2, w1, w2,
        have_first, a1, a2):
    """Classical RK4 on (q1, q2, qd1, qd2); locked joints keep qd = 0. ``have_first``:
    (a1, a2) already is the derivative at the start (same bits, one evaluation saved)."""
    if not have_first:
        a1, a2 = derivative(p, fr1, fr2, stribeck_on, v1, v2, lock1, lock2, side1, side2,
                            q1, q2, w1, w2)
    b1, b2 = derivative(p, fr1, fr2, stribeck_on, v1, v2, lock1, lock2, side1, side2,
                        q1 + 0.5 * h * w1, q2 + 0.5 * h * w2,
                        w1 + 0.5 * h * a1, w2 + 0.5 * h * a2)
    k2q1, k2q2 = w1 + 0.5 * h * a1, w2 + 0.5 * h * a2
    c1, c2 = derivative(p, fr1, fr2, stribeck_on, v1, v2, lock1, lock2, side1, side2,
                        q1 + 0.5 * h * k2q1, q2 + 0.5 * h * k2q2,
                        w1 + 0.5 * h * b1, w2 + 0.5 * h * b2)
    k3q1, k3q2 = w1 + 0.5 * h * b1, w2 + 0.5 * h * b2
    d1, d2 = derivative(p, fr1, fr2, stribeck_on, v1, v2, lock1, lock2, side1, side2,
                        q1 + h * k3q1, q2 + h * k3q2, w1 + h * c1, w2 + h * c2)
    k4q1, k4q2 = w1 + h * c1, w2 + h * c2
    s = h / 6.0
    nq1 = q1 + s * (w1 + 2.0 * k2q1 + 2.0 * k3q1 + k4q1)
    nq2 = q2 + s * (w2 + 2.0 * k2q2 + 2.0 * k3q2 + k4q2)
    nw1 = 0.0 if lock1 else w1 + s * (a1 + 2.0 * b1 + 2.0 * c1 + d1)
    nw2 = 0.0 if lock2 else w2 + s * (a2 + 2.0 * b2 + 2.0 * c2 + d2)
    return nq1, nq2, nw1, nw2


@jitable
def breakaway(fr, required, lock, side):
    """A locked joint whose holding friction exceeds Fs breaks away in the direction of
    the net torque: (lock, side, broke)."""
    if not lock:
        return lock, side, False
    direction = 1.0 if required > 0.0 else -1.0
    fs = fr[FS_POS] if direction > 0.0 else fr[FS_NEG]
    if abs(required) > fs:
        return False, direction, True
    return lock, side, False


@jitable
def plant_substep_detail(p, fr1, fr2, stribeck_on, h, v1, v2, q1, q2, qd1, qd2):
    """One sub-step of the plant (see :mod:`twolink_core.model.plant`), with what it decided:
    (q1, q2, qd1, qd2, lock1, lock2, side1, side2, req1, req2); the velocities are before
    the reversal rule (:func:`end_of_substep`), ``req`` the friction holding a locked
    joint."""
    if not stribeck_on:
        q1, q2, qd1, qd2 = rk4(p, fr1, fr2, False, v1, v2, False, False, 1.0, 1.0, h,
                               q1, q2, qd1, qd2, False, 0.0, 0.0)
        # no friction, no reversal rule: each joint's side is its own direction
        return (q1, q2, qd1, qd2, False, False, 1.0 if qd1 >= 0.0 else -1.0,
                1.0 if qd2 >= 0.0 else -1.0, 0.0, 0.0)
    cand1 = abs(qd1) < p[P_V_STICK]
    cand2 = abs(qd2) < p[P_V_STICK]
    side1 = 1.0 if qd1 > 0.0 else -1.0
    side2 = 1.0 if qd2 > 0.0 else -1.0
    qw1 = 0.0 if cand1 else qd1
    qw2 = 0.0 if cand2 else qd2
    r1, r2 = bias(p, q1, q2, qw1, qw2, v1, v2)
    lock1, lock2 = cand1, cand2
    acc1 = acc2 = req1 = req2 = 0.0
    for _ in range(2):                    # at most one break-away changes the other
        f1 = 0.0 if lock1 else sliding(fr1, qw1, side1)
        f2 = 0.0 if lock2 else sliding(fr2, qw2, side2)
        acc1, acc2, req1, req2 = locked_accel(p, q2, r1, r2, f1, f2, lock1, lock2)
        lock1, side1, broke1 = breakaway(fr1, req1, lock1, side1)
        lock2, side2, broke2 = breakaway(fr2, req2, lock2, side2)
        if not (broke1 or broke2):
            break
    if lock1 and lock2:                   # both stuck: RK4 would add exactly zero
        return q1, q2, 0.0, 0.0, True, True, side1, side2, req1, req2
    if lock1:
        qd1 = 0.0
    if lock2:
        qd2 = 0.0
    # without a break-away the last check evaluated exactly RK4's first derivative
    reuse = lock1 == cand1 and lock2 == cand2
    q1, q2, qd1, qd2 = rk4(p, fr1, fr2, True, v1, v2, lock1, lock2, side1, side2, h,
                           q1, q2, qd1, qd2, reuse, acc1, acc2)
    return q1, q2, qd1, qd2, lock1, lock2, side1, side2, req1, req2


@jitable
def end_of_substep(p, q2, qd1, qd2, lock1, lock2, side1, side2):
    """A joint that reversed inside the sub-step ends it at rest (re-examined next time):
    (qd1, qd2). Its velocity past zero came from friction acting on the frozen side after
    the stop; taking it back is an impulse at that joint alone, so the other joint keeps
    its generalised momentum ``M_ii qd_i + M_ik qd_k`` (``qd_i += M_ik / M_ii * qd_k``),
    unless it was locked through the sub-step (then its friction held it).
    Zeroing the velocity alone would hand the other joint a torque no real arm has (up to
    a few mN m on a joint whose neighbour sticks and slips while it moves)."""
    stop1 = not lock1 and qd1 * side1 < 0.0
    stop2 = not lock2 and qd2 * side2 < 0.0
    if stop1 and stop2:
        return 0.0, 0.0
    if stop1:
        # a locked neighbour was held through the sub-step: its friction took the impulse
        return 0.0, qd2 if lock2 else qd2 + (p[P_D] + p[P_B] * math.cos(q2)) / p[P_D22] * qd1
    if stop2:
        c2 = math.cos(q2)
        return (qd1 if lock1 else qd1 + (p[P_D] + p[P_B] * c2) / (p[P_A] + 2.0 * p[P_B] * c2)
                * qd2), 0.0
    return qd1, qd2


@jitable
def friction_torque(fr, stribeck_on, qd, lock, side, required):
    """The friction torque at a joint after a sub-step: what holds it, or eq. (42) on its
    sliding side (``qd`` before the reversal rule)."""
    if not stribeck_on:
        return 0.0
    return required if lock else sliding(fr, qd, side)


@jitable
def plant_substep(p, fr1, fr2, stribeck_on, h, v1, v2, q1, q2, qd1, qd2):
    """One sub-step of the plant: the new state (q1, q2, qd1, qd2)."""
    q1, q2, qd1, qd2, lock1, lock2, side1, side2, _, _ = plant_substep_detail(
        p, fr1, fr2, stribeck_on, h, v1, v2, q1, q2, qd1, qd2)
    qd1, qd2 = end_of_substep(p, q2, qd1, qd2, lock1, lock2, side1, side2)
    return q1, q2, qd1, qd2


@jitable
def motor_torque(p, voltage, speed):
    """Output-shaft torque of the motor line ``k_tau (V - k_emf w)``."""
    return p[P_K_TAU] * (voltage - p[P_K_EMF] * speed)


@jitable
def inverse_dynamics(p, q1, q2, qd1, qd2, qdd1, qdd2):
    """Joint torques ``tau = M(q) qdd + h(q, qd) + G(q)`` (eq. 15-24, rotor armature on
    the diagonal) from the plant row of the controller's model."""
    c2 = math.cos(q2)
    hh = -p[P_B] * math.sin(q2)
    g12 = p[P_G2] * math.cos(q1 + q2)
    m12 = p[P_D] + p[P_B] * c2
    tau1 = (p[P_A] + 2.0 * p[P_B] * c2) * qdd1 + m12 * qdd2 \
        + hh * qd2 * qd2 + 2.0 * hh * qd1 * qd2 + p[P_G1] * math.cos(q1) + g12
    tau2 = m12 * qdd1 + p[P_D22] * qdd2 - hh * qd1 * qd1 + g12
    return tau1, tau2


# -- controller: eq. (41), eq. (42) as a compensator, the command of one joint --------------

@jitable
def clamp(x, lo, hi):
    """Python's ``min(hi, max(lo, x))`` exactly (the first argument wins ties)."""
    y = x if x > lo else lo
    return y if y < hi else hi


@jitable
def pid_update(g, i_term, error, dt, error_dot, offset):
    """One sample of eq. (41) in SI with saturation and anti-windup.

    The integral is stored multiplied by Ki; this sample's ``Ki e dt`` is added before the
    output is formed (the paper's per-sample sum includes e[k]), then anti-windup corrects
    it. ``offset`` is the rest of the actuator command (compensator, feedforward): the
    limits apply to ``pid + offset``. Returns (PID output, new integral, P, D, unsaturated).
    """
    i_candidate = i_term + g[G_I] * error * dt
    p = g[G_P] * error
    d = g[G_D] * error_dot
    lo, hi = g[G_U_MIN] - offset, g[G_U_MAX] - offset
    unsat = p + i_candidate + d
    out = clamp(unsat, lo, hi)
    if g[G_ANTIWINDUP] == ANTIWINDUP_CONDITIONAL:
        if out != unsat and error * unsat > 0.0:
            i_candidate = i_term          # saturated and pushing further: freeze
            unsat = p + i_candidate + d
            out = clamp(unsat, lo, hi)
    elif g[G_ANTIWINDUP] == ANTIWINDUP_BACK_CALCULATION:
        tt = g[G_TRACKING_TIME]
        if math.isfinite(tt):
            i_candidate += dt * (out - unsat) / tt
    return out, clamp(i_candidate, g[G_U_MIN] - g[G_U_MAX], g[G_U_MAX] - g[G_U_MIN]), p, d, unsat


@jitable
def compensator(c, source, dead_zone, band, v_measured, v_desired, error):
    """The compensator's voltage (eq. 42 in volts and rad/s, see
    :class:`~twolink_core.control.controller.CompensatorConfig`): on the measured velocity
    (``measured``), the desired one (``desired``), or the desired one and, at standstill,
    a Coulomb-level push towards the error ramped over ``band`` (``hybrid``)."""
    if source == SOURCE_MEASURED and abs(v_measured) > dead_zone:
        return stribeck(v_measured, c)
    if source != SOURCE_MEASURED and abs(v_desired) > dead_zone:
        return stribeck(v_desired, c)
    if source == SOURCE_HYBRID and error != 0.0:
        ramp = clamp(error / band, -1.0, 1.0)
        return ramp * (c[FC_POS] if ramp > 0.0 else c[FC_NEG])
    return 0.0


@jitable
def control_joint(ctrl, g, comp, i_term, dt, q_d, qd_d, q_meas, qd_meas, ff_volts):
    """The controller's command for one joint at one sample: PID (derivative on the
    measured velocity) plus compensator plus feedforward, clamped to the output limits.
    Returns (pwm counts, volts, P, new integral, D, friction volts, error, PID output,
    unsaturated PID)."""
    error = q_d - q_meas
    fric = 0.0
    if ctrl[C_MODE] != MODE_PID:
        fric = compensator(comp, ctrl[C_SOURCE], ctrl[C_DEAD_ZONE], ctrl[C_BAND], qd_meas,
                           qd_d, error)
    offset = fric + ff_volts
    u_pid, i_term, p, d, unsat = pid_update(g, i_term, error, dt, qd_d - qd_meas, offset)
    volts = clamp(u_pid + offset, g[G_U_MIN], g[G_U_MAX])
    return volts / ctrl[C_VOLTS_PER_COUNT], volts, p, i_term, d, fric, error, u_pid, unsat


@jitable
def feedforward_volts(ctrl, model, q1, q2, qd1, qd2, qdd1, qdd2):
    """Model feedforward of the reference, in volts (0 unless the mode uses it)."""
    if ctrl[C_FF_PER_NM] <= 0.0:
        return 0.0, 0.0
    tau1, tau2 = inverse_dynamics(model, q1, q2, qd1, qd2, qdd1, qdd2)
    return ctrl[C_FF_PER_NM] * tau1, ctrl[C_FF_PER_NM] * tau2


# -- reference, encoder, bridge --------------------------------------------------------------

@jitable
def quintic(tau):
    """Rest-to-rest quintic s, ds/dtau, d2s/dtau2 on tau in [0, 1] (clamped outside)."""
    if tau <= 0.0:
        return 0.0, 0.0, 0.0
    if tau >= 1.0:
        return 1.0, 0.0, 0.0
    t2 = tau * tau
    return (t2 * tau * (10.0 - 15.0 * tau + 6.0 * t2),
            30.0 * t2 * (1.0 - 2.0 * tau + t2),
            60.0 * tau * (1.0 - 3.0 * tau + 2.0 * t2))


@jitable
def reference(tr, j, t):
    """(position, velocity, acceleration) of joint ``j`` (0, 1) at time ``t``: a step at
    ``start``, a sinusoid, or a rest-to-rest quintic move of ``duration`` from ``start``."""
    base = 3 + T_JOINT * j
    kind, start, duration = tr[T_KIND], tr[T_START], tr[T_DURATION]
    initial, target = tr[base + T_INITIAL], tr[base + T_TARGET]
    if kind == KIND_STEP:
        return (target if t >= start else initial), 0.0, 0.0
    if kind == KIND_SINUSOID:
        amplitude = tr[base + T_AMPLITUDE]
        w = 2.0 * math.pi * tr[base + T_FREQUENCY]
        arg = w * t + tr[base + T_PHASE]
        return (tr[base + T_OFFSET] + amplitude * math.sin(arg), amplitude * w * math.cos(arg),
                -amplitude * w * w * math.sin(arg))
    span = target - initial
    s, ds, dds = quintic((t - start) / duration)
    return initial + span * s, span * ds / duration, span * dds / duration ** 2


@jitable
def encoder_counts(q, rad_per_count):
    """The counter of an incremental encoder zeroed at q = 0: whole counts, floored."""
    return math.floor(q / rad_per_count)


@jitable
def encoder_velocity(counts, old_counts, span_s, rad_per_count):
    """Count difference over the window's span (0 for an empty span)."""
    if span_s > 0.0:
        return (counts - old_counts) * rad_per_count / span_s
    return 0.0


@jitable
def pwm_duty(pwm_counts, limit):
    """Signed integer duty the timer can produce: clamp, then round half away from zero."""
    x = clamp(pwm_counts, -limit, limit)
    return math.copysign(math.floor(abs(x) + 0.5), x) + 0.0


@jitable
def duty_voltage(duty, supply_v, limit):
    """Average bridge output voltage for a signed integer duty."""
    return duty * supply_v / limit


# -- the loop of one arm, compiled for the batch ---------------------------------------------

prange = range                        # numba.prange once compiled (compile_kernel)


#: Tracking figures accumulated over a run (one value per joint each): the batch's
#: :func:`run_arm` and :func:`accumulate_series` (bags, the scalar simulator) both use
#: :func:`accumulate_error` and :func:`count_saturated`, so every tool computes them alike
#: (the running sums stay in registers; :func:`store_errors` writes them out).
METRIC_FIELDS = ('sum_sq_error', 'max_error', 'sum_final_error', 'saturated_samples',
                 'final_position')
M_SUM_SQ, M_MAX, M_SUM_FINAL, M_SATURATED, M_FINAL_POSITION = range(len(METRIC_FIELDS))


@jitable
def accumulate_error(sq1, sq2, max1, max2, fin1, fin2, k, final_from, err1, err2):
    """Sample ``k``'s absolute tracking errors added to the running figures (sums of
    squares, maxima, sums over the final window), returned updated."""
    sq1 += err1 * err1
    sq2 += err2 * err2
    max1 = err1 if err1 > max1 else max1
    max2 = err2 if err2 > max2 else max2
    if k >= final_from:
        fin1 += err1
        fin2 += err2
    return sq1, sq2, max1, max2, fin1, fin2


@jitable
def store_errors(acc, sq1, sq2, max1, max2, fin1, fin2):
    """The running figures into the accumulator array."""
    acc[M_SUM_SQ, 0], acc[M_SUM_SQ, 1] = sq1, sq2
    acc[M_MAX, 0], acc[M_MAX, 1] = max1, max2
    acc[M_SUM_FINAL, 0], acc[M_SUM_FINAL, 1] = fin1, fin2


@jitable
def count_saturated(acc, duty1, duty2, limit):
    """Count a control sample whose duty is at the bridge's limit."""
    if abs(duty1) >= limit:
        acc[M_SATURATED, 0] += 1.0
    if abs(duty2) >= limit:
        acc[M_SATURATED, 1] += 1.0


def accumulate_series(reference, position, pwm, pwm_limit, final_from, acc):
    """The tracking figures of recorded series (rows: samples; columns: joints); ``pwm``
    holds one row per control sample (the PWM commands). Returns the number of control
    samples. Plain Python, and not compiled: a recorded run is a few ten thousand rows
    (tens of milliseconds here), while importing numba and loading a compiled function
    costs a process about 1.4 s of CPU; the arithmetic is :func:`run_arm`'s, in its order,
    so the figures are the batch's bit for bit."""
    sq1 = sq2 = max1 = max2 = fin1 = fin2 = 0.0
    last = None
    for k, (ref, pos) in enumerate(zip(np.asarray(reference).tolist(),
                                       np.asarray(position).tolist())):
        sq1, sq2, max1, max2, fin1, fin2 = accumulate_error(
            sq1, sq2, max1, max2, fin1, fin2, k, final_from, abs(ref[0] - pos[0]),
            abs(ref[1] - pos[1]))
        last = pos
    if last is not None:
        acc[M_FINAL_POSITION, 0], acc[M_FINAL_POSITION, 1] = last[0], last[1]
    store_errors(acc, sq1, sq2, max1, max2, fin1, fin2)
    pwm_rows = np.asarray(pwm).tolist()
    for p1, p2 in pwm_rows:
        count_saturated(acc, pwm_duty(p1, pwm_limit), pwm_duty(p2, pwm_limit), pwm_limit)
    return len(pwm_rows)


@_njit()
def plant_step(p, fr1, fr2, stribeck_on, substeps, h, v1, v2, q1, q2, qd1, qd2):
    """One plant step of ``substeps`` sub-steps of length ``h`` with the voltages held:
    :meth:`twolink_core.model.plant.Plant.step`'s arithmetic (Stribeck or Coulomb/viscous),
    compiled, for loops that need only the new (q1, q2, qd1, qd2), one step at a time
    (the identification program's offline run)."""
    for _ in range(substeps):
        q1, q2, qd1, qd2 = plant_substep(p, fr1, fr2, stribeck_on, h, v1, v2, q1, q2, qd1,
                                         qd2)
    return q1, q2, qd1, qd2


@_njit()
def run_arm(p, fr1, fr2, stribeck_on, substeps, dt, ctrl, gains1, gains2, comp1, comp2,
            model, ctrl_dt, control_divisor, traj, traj_divisor, period_ns, n_steps, q_init,
            pwm_limit, supply_v, rad_per_count, window, record_every, final_from, rec_q,
            rec_ref, rec_v, metrics):
    """One arm through the lockstep schedule of :class:`~twolink_core.sim.simulation.LoopStep`
    for ``n_steps``: encoder, reference, controller and bridge at their steps, then the
    plant. Records every ``record_every`` steps; accumulates the tracking figures of
    :data:`METRIC_FIELDS` into ``metrics`` (shape (len(METRIC_FIELDS), 2)); returns the
    number of control samples."""
    hist1 = np.zeros(window + 1)
    hist2 = np.zeros(window + 1)
    q1, q2 = q_init[0], q_init[1]
    qd1 = qd2 = 0.0
    i1 = i2 = 0.0
    volt1 = volt2 = 0.0
    h = dt / substeps
    n_control = 0
    slot = -1                       # ring buffer of the last window + 1 counts
    n_hist = 0
    to_control = 0                  # counters instead of k % divisor
    to_traj = 0
    rp1 = rp2 = rv1 = rv2 = ra1 = ra2 = 0.0
    sq1 = sq2 = max1 = max2 = fin1 = fin2 = 0.0
    last1, last2 = q1, q2
    to_record = 0
    r = 0
    for k in range(n_steps):
        # the encoder samples the state at t_k
        c1 = float(encoder_counts(q1, rad_per_count))
        c2 = float(encoder_counts(q2, rad_per_count))
        slot = slot + 1 if slot < window else 0
        hist1[slot] = c1
        hist2[slot] = c2
        if n_hist < window + 1:
            n_hist += 1
            oldest = 0
        else:
            oldest = slot + 1 if slot < window else 0
        span = (n_hist - 1) * dt
        vel1 = encoder_velocity(c1, hist1[oldest], span, rad_per_count)
        vel2 = encoder_velocity(c2, hist2[oldest], span, rad_per_count)
        # the reference held since the last trajectory step
        if to_traj == 0:
            to_traj = traj_divisor
            t = float(k * period_ns) / 1.0e9        # = timing.stamp_ns(k) / NS_PER_S
            rp1, rv1, ra1 = reference(traj, 0, t)
            rp2, rv2, ra2 = reference(traj, 1, t)
        to_traj -= 1
        # controller and bridge
        if to_control == 0:
            to_control = control_divisor
            n_control += 1
            ff1, ff2 = feedforward_volts(ctrl, model, rp1, rp2, rv1, rv2, ra1, ra2)
            pwm1, _, _, i1, _, _, _, _, _ = control_joint(ctrl, gains1, comp1, i1, ctrl_dt,
                                                          rp1, rv1, c1 * rad_per_count, vel1,
                                                          ff1)
            pwm2, _, _, i2, _, _, _, _, _ = control_joint(ctrl, gains2, comp2, i2, ctrl_dt,
                                                          rp2, rv2, c2 * rad_per_count, vel2,
                                                          ff2)
            duty1 = pwm_duty(pwm1, pwm_limit)
            duty2 = pwm_duty(pwm2, pwm_limit)
            volt1 = duty_voltage(duty1, supply_v, pwm_limit)
            volt2 = duty_voltage(duty2, supply_v, pwm_limit)
            count_saturated(metrics, duty1, duty2, pwm_limit)
        to_control -= 1
        # the tracking figures and the record of row k (state at t_k, command after)
        sq1, sq2, max1, max2, fin1, fin2 = accumulate_error(
            sq1, sq2, max1, max2, fin1, fin2, k, final_from, abs(rp1 - q1), abs(rp2 - q2))
        last1, last2 = q1, q2
        if to_record == 0:
            to_record = record_every
            rec_q[r, 0], rec_q[r, 1] = q1, q2
            rec_ref[r, 0], rec_ref[r, 1] = rp1, rp2
            rec_v[r, 0], rec_v[r, 1] = volt1, volt2
            r += 1
        to_record -= 1
        # the plant integrates t_k -> t_k+1 with the held voltages
        for _ in range(substeps):
            q1, q2, qd1, qd2 = plant_substep(p, fr1, fr2, stribeck_on, h, volt1, volt2,
                                             q1, q2, qd1, qd2)
    store_errors(metrics, sq1, sq2, max1, max2, fin1, fin2)
    metrics[M_FINAL_POSITION, 0], metrics[M_FINAL_POSITION, 1] = last1, last2
    return n_control


@_njit(parallel=True)
def run_batch(plant, fric, stribeck_on, substeps, dt, ctrl, gains, comp, models, ctrl_dt,
              control_divisor, traj, traj_divisor, period_ns, n_steps, q_init, drive,
              encoder, record_every, final_from, rec_q, rec_ref, rec_v, metrics, controls):
    """:func:`run_arm` for every arm, one arm per thread."""
    for a in prange(plant.shape[0]):
        controls[a] = run_arm(plant[a], fric[a, 0], fric[a, 1], stribeck_on, substeps, dt,
                              ctrl[a], gains[a, 0], gains[a, 1], comp[a, 0], comp[a, 1],
                              models[a], ctrl_dt, control_divisor, traj[a], traj_divisor,
                              period_ns, n_steps, q_init[a], drive[a, 0], drive[a, 1],
                              encoder[a, 0], int(encoder[a, 1]), record_every, final_from,
                              rec_q[a], rec_ref[a], rec_v[a], metrics[a])
