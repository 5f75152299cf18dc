"""What an identification record says about the arm: the breakaway and Stribeck
fits of eq. (42), the gravity moments, and the robot and controller sections
they give (no ROS). The record is :mod:`twolink_core.ident.program`'s;
:func:`analyze` is the entry point.
"""
from __future__ import annotations

from dataclasses import dataclass
from dataclasses import field
import math

import numpy as np
from numpy.typing import NDArray

from twolink_core.errors import ParameterError
from twolink_core.ident.program import PROBE_FIRST_COUNT
from twolink_core.ident.program import RUN_TAIL_S
from twolink_core.ident.program import IdentificationPlan
from twolink_core.ident.program import Record
from twolink_core.model.dynamics import ArmModel
from twolink_core.model.dynamics import coriolis
from twolink_core.model.dynamics import gravity
from twolink_core.model.dynamics import gravity_moments
from twolink_core.model.dynamics import mass_matrix
from twolink_core.model.params import RobotParams
from twolink_core.model.params import StribeckParams

#: a constant-velocity run whose count intervals vary more than this (coefficient of
#: variation) was sticking and slipping, not sliding
STICK_SLIP_CV = 0.5
#: ... or whose longest count interval exceeds this many times the interval its speed gives
STICK_FACTOR = 2.0
#: the runs the Stribeck fit uses are at least this many times its vs (see
#: :func:`fit_stribeck_runs`): below about 2 vs a run's speed still swings enough for its
#: mean friction to lie above eq. (42) at its mean speed (seen: +2.4 mN m at 1.9 vs on
#: joint 2), which took vs up to 6.5 % high with 1.3
SLIDE_FROM_VS = 2.0
#: ... of the sets of runs consistent with that, the largest whose RMS residual is within
#: this factor (plus the floor) of the best set's
FIT_RMS_SLACK = 1.5
FIT_RMS_FLOOR_NM = 2e-4
#: vs counts as identified when the Stribeck fit's own standard deviation of it is at
#: most this share of it. Measured on random plants as in the tests: 0.4-1.0 % where the
#: dip is a fifth or more of Fs (vs then within 5 %), 4-74 % or unbounded where Fs - Fc
#: is 2 % of Fs (vs off by 12-140 %)
VS_RESOLVED_REL = 0.02
#: the Stribeck fit keeps vs at most the fastest run's speed over this
VS_MAX_SHARE = 5.0


@dataclass
class Probe:
    """One breakaway ramp: the motor torque when the joint moved."""

    joint: int
    pose_rad: float
    direction: float
    torque_nm: float                #: motor torque at the breakaway instant
    angles: tuple                   #: where it stood


@dataclass
class Run:
    """One constant-velocity run's window averages."""

    joint: int
    direction: float
    speed_rad_s: float              #: measured mean speed (window-weighted, see
                                    #: :func:`window_balance`)
    friction_nm: float              #: friction magnitude over the window
    interval_cv: float              #: spread of the count intervals (see STICK_SLIP_CV)
    counts: int
    sliding: bool
    attained: bool = True           #: not held back by a saturated bridge
    commanded_rad_s: float = 0.0
    used: bool = False              #: in the eq. (42) fit (see fit_stribeck_runs)


@dataclass
class UnresolvedVs:
    """A side whose Stribeck velocity the runs do not resolve (its dip is too flat): the
    fitted value stays in the model (the dip it shapes is too small to matter much),
    with the bound the data give."""

    joint: int
    side: str
    vs_rad_s: float
    vs_std_rad_s: float             #: the fit's standard deviation (inf: unbounded)
    dip_nm: float                   #: Fs - Fc as fitted [N m]
    fs_nm: float

    def text(self) -> str:
        low, high = (self.vs_rad_s + k * 2.0 * self.vs_std_rad_s for k in (-1, 1))
        if not math.isfinite(high):
            bound = 'the data do not bound it'
        elif low <= 0.0:
            bound = f'the data only bound it above: vs < {high:.3g} rad/s (2 sigma)'
        else:
            bound = f'the data put it between {low:.3g} and {high:.3g} rad/s (2 sigma)'
        return (f'joint {self.joint + 1} {self.side}: vs not identifiable: the Stribeck dip '
                f'(Fs - Fc = {self.dip_nm:.3g} N m, {100 * self.dip_nm / self.fs_nm:.1f} % of '
                f'Fs) is below what the runs resolve; {bound}; the model keeps '
                f'{self.vs_rad_s:.3g} rad/s, and whatever vs is, the friction it shapes '
                f'changes by less than the dip, {self.dip_nm:.3g} N m')


@dataclass
class IdentificationResult:
    """The identified model: friction per joint, gravity, and the evidence."""

    friction: list                  #: StribeckParams per identified joint index (or None)
    gravity_nm: tuple               #: (g (m1 lg1 + m2 l1), g m2 lg2) [N m]
    probes: list
    runs: list
    problems: list                  #: what could not be identified, and why
    unresolved_vs: list = field(default_factory=list)  #: UnresolvedVs (vs not identified)

    def to_dict(self) -> dict:
        return {'friction': [f.to_dict() if f is not None else None for f in self.friction],
                'gravity_nm': list(self.gravity_nm),
                'probes': [vars(p) for p in self.probes],
                'runs': [vars(r) for r in self.runs], 'problems': list(self.problems),
                'unresolved_vs': [vars(u) for u in self.unresolved_vs]}


def count_centre(angles: NDArray, rad_per_count: float) -> NDArray:
    """The best estimate of the true angles behind encoder angles: the middle of their
    count. The encoder floors (``q`` in ``[n, n + 1)`` counts reads ``n``), so its angle is
    half a count low on average: at the hanging pose that is about 1 mN m of gravity on
    joint 1, 2 % of a typical Fs - Fc."""
    return np.asarray(angles, dtype=float) + 0.5 * rad_per_count


def breakaway_time(times: NDArray, counts_moved: NDArray, later: int = 4,
                   first: int = 1) -> float:
    """Breakaway instant from the first sample at ``first`` and at ``later`` counts moved:
    from rest the angle grows as ``a (t - tb)^2 / 2``, so sqrt(counts) is linear in t, and
    the line through those two points crosses zero at tb."""
    i1 = int(np.argmax(counts_moved >= first))
    ik = int(np.argmax(counts_moved >= later))
    t1, tk = times[i1], times[ik]
    r1, rk = math.sqrt(first), math.sqrt(later)
    return float(t1 - (tk - t1) * r1 / (rk - r1))


def _probes(record: Record, robot: RobotParams, rpc: float, later: int) -> tuple[list, list]:
    probes, problems = [], []
    kt = robot.motor.torque_per_volt
    for seg in record.segments:
        if seg.kind != 'ramp' or math.isnan(seg.t_end) or seg.superseded:
            continue
        if not seg.broke:
            problems.append(f'joint {seg.joint + 1} never broke away '
                            f'{"up" if seg.direction > 0 else "down"} at pose '
                            f'{math.degrees(seg.pose_rad):+.1f} deg (ramp reached the '
                            'limit voltage)')
            continue
        sel = (record.time >= seg.t_start) & (record.time <= seg.t_end + 1e-9)
        t = record.time[sel]
        moved = seg.direction * (np.floor(record.position[sel, seg.joint] / rpc)
                                 - seg.start_counts)
        tb = breakaway_time(t, moved, later, PROBE_FIRST_COUNT)
        # The bridge's voltage is a staircase of duty levels and the joint is stuck between
        # steps, so it broke away at a step: the one nearest the extrapolated instant. The
        # static friction lies between the level before that step and the level after it:
        # take the middle (at most half a duty step off).
        # Only the levels of the ramp's slow part count (and the one it entered it with):
        # a joint that creeps away (a flat dip: little torque left to accelerate it) puts
        # the extrapolated instant far back, into the fast part, where the levels pass
        # in milliseconds (seen: 0.4 V early with a 0.1 V band); a probe that moved
        # before its slow part was repeated (Segment.superseded).
        volts_seen = record.voltage[sel, seg.joint]
        switches = np.flatnonzero(np.diff(volts_seen) != 0.0) + 1
        switches = switches[t[switches] <= t[int(np.argmax(moved >= PROBE_FIRST_COUNT))]]
        entered = switches[t[switches] <= seg.t_slow + 1e-9]
        if len(entered):
            switches = switches[switches >= entered[-1]]
        if not len(switches):
            problems.append(f'joint {seg.joint + 1}: a breakaway at pose '
                            f'{math.degrees(seg.pose_rad):+.1f} deg came before its ramp '
                            'moved the voltage')
            continue
        k = switches[int(np.argmin(np.abs(t[switches] - tb)))]
        volts = 0.5 * (volts_seen[k] + volts_seen[k - 1])
        probes.append(Probe(seg.joint, seg.pose_rad, seg.direction, float(kt * volts),
                            tuple(count_centre(record.position[sel][0], rpc))))
    return probes, problems


def fit_breakaway(probes: list, step_nm: float) -> tuple[dict, tuple, list]:
    """Static friction and gravity together from every probe, by linear least squares
    (eq. 23-24 and eq. 42 at rest): up, the motor torque at breakaway is ``G(q) + Fs+``;
    down, ``G(q) - Fs-``; with ``G1 = theta1 cos q1 + theta2 cos(q1 + q2)`` and
    ``G2 = theta2 cos(q1 + q2)``. Returns ``({joint: (Fs+, Fs-)}, (theta1, theta2), the
    probes left out)``, NaN for what the probes do not determine.

    A probe's torque is known to a duty step only (it is the middle of the two levels
    about the breakaway), but the poses put gravity at a different place in that step
    each time, so the fit over all of them resolves Fs far finer than any one probe (the
    hanging pose alone would repeat the same error). Fs is taken as the same at every
    pose, as eq. (42) has it. A probe more than two duty steps (``step_nm`` of torque)
    off the fit of the others broke away for another reason (a jolt from the other
    joint, a ramp started moving): it is left out, and returned as the third value."""
    kept = list(probes)
    fs, theta, residual = _fit_breakaway_once(kept)
    for _ in range(len(probes)):
        if residual is None:
            break
        worst = int(np.argmax(np.abs(residual)))
        if abs(residual[worst]) <= 2.0 * step_nm:
            break
        kept.pop(worst)
        fs, theta, residual = _fit_breakaway_once(kept)
    return fs, theta, [p for p in probes if p not in kept]


def _fit_breakaway_once(probes: list) -> tuple[dict, tuple, NDArray | None]:
    joints = sorted({p.joint for p in probes})
    sides = [(j, d) for j in joints for d in (1.0, -1.0)
             if any(p.joint == j and p.direction == d for p in probes)]
    both = 0 in joints and 1 in joints
    rows, rhs = [], []
    for p in probes:
        q1, q2 = p.angles
        if both:
            grav = [math.cos(q1), math.cos(q1 + q2)] if p.joint == 0 \
                else [0.0, math.cos(q1 + q2)]
        else:
            # one joint only: joint 1's probes (link 2 hanging) see theta1 + theta2 together
            grav = [math.cos(q1)] if p.joint == 0 else [math.cos(q1 + q2)]
        rows.append(grav + [p.direction if (p.joint, p.direction) == side else 0.0
                            for side in sides])
        rhs.append(p.torque_nm)
    n_grav = 2 if both else 1
    if len(rows) <= n_grav + len(sides) or p_rank(np.array(rows)) < n_grav + len(sides):
        return {j: (math.nan, math.nan) for j in joints}, (math.nan, math.nan), None
    coef, *_ = np.linalg.lstsq(np.array(rows), np.array(rhs), rcond=None)
    residual = np.array(rhs) - np.array(rows) @ coef
    fs = {j: tuple(float(coef[n_grav + sides.index((j, d))]) if (j, d) in sides else math.nan
                   for d in (1.0, -1.0)) for j in joints}
    if both:
        theta = (float(coef[0]), float(coef[1]))
    elif joints == [1]:
        theta = (math.nan, float(coef[0]))
    else:
        theta = (math.nan, math.nan)
    return fs, theta, residual


def p_rank(a: NDArray) -> int:
    """Numerical rank of a regressor (the fit needs both columns excited)."""
    return int(np.linalg.matrix_rank(a, tol=1e-6 * max(1.0, float(np.abs(a).max()))))


def window_weights(t: NDArray) -> tuple[NDArray, NDArray, NDArray]:
    """A smooth window over the samples ``t`` and its first and second time derivatives:
    ``w = sin^2(pi s)``, ``s`` from 0 to 1 over the span, so ``w`` and ``w'`` are 0 at both
    ends."""
    span = t[-1] - t[0]
    phase = math.pi * (t - t[0]) / span
    w = np.sin(phase) ** 2
    w1 = (math.pi / span) * np.sin(2.0 * phase)
    w2 = 2.0 * (math.pi / span) ** 2 * np.cos(2.0 * phase)
    return w, w1, w2


def held_mean(t: NDArray, volts: NDArray) -> float:
    """The :func:`window_weights` mean of a voltage held from each sample to the next (as
    the bridge holds a duty), integrated exactly (``int sin^2`` in closed form): where
    samples were lost on the way (through QEMU beside a busy core, stretches of 2-15 ms
    while a run's PID swung its voltage by 4 V) a trapezoid across the gap would weight
    the voltage after it as if applied before."""
    span = t[-1] - t[0]
    cumulative = 0.5 * (t - t[0]) - span / (4.0 * math.pi) * np.sin(2.0 * math.pi
                                                                      * (t - t[0]) / span)
    return float(np.dot(volts[:-1], np.diff(cumulative)) / (0.5 * span))


def window_balance(t: NDArray, q: NDArray, volts: NDArray, j: int, model: ArmModel,
                   kt: float, ke: float) -> tuple[float, float, float, float]:
    """Joint ``j``'s torque balance of eq. (10) averaged with :func:`window_weights`:
    (motor torque, velocity, gravity, inertia) means [N m, rad/s]. Integrating by parts
    moves every derivative onto the window (``int w qd = -int w' q``, ``int w qdd =
    int w'' q``, the end terms being 0), so only encoder angles enter, never a
    differentiated count; averaged over the window their quantisation cancels. The mass
    matrix is taken at the window's middle. The inertia mean includes the Coriolis and
    centrifugal torque of eq. (17)-(18) at both joints' window speeds (the weighted mean
    of ``sin q2`` times the speeds' products): nought when the other joint is held, and
    what a run of both joints together couples into each (its ``b`` is the identified
    gravity's, as the rest of ``model``)."""
    w, w1, w2 = window_weights(t)
    area = float(np.trapezoid(w, t))
    speeds = [float(-np.trapezoid(w1 * q[:, k], t) / area) for k in (0, 1)]
    qdd = [float(np.trapezoid(w2 * q[:, k], t) / area) for k in (0, 1)]
    m_row = mass_matrix(model, q[len(q) // 2])[j]
    # coriolis() is linear in sin q2: its mean at the mean speeds, from one unit of it
    sin_q2 = float(np.trapezoid(w * np.sin(q[:, 1]), t) / area)
    unit_sin = np.array([0.0, math.pi / 2.0])
    coupling = float(coriolis(model, unit_sin, np.array(speeds))[j]) * sin_q2
    inertia = float(m_row[0] * qdd[0] + m_row[1] * qdd[1]) + coupling
    tau_motor = kt * (held_mean(t, volts) - ke * speeds[j])
    g_mean = float(np.trapezoid(w * gravity(model, q)[:, j], t) / area)
    return tau_motor, speeds[j], g_mean, inertia


def count_intervals(t: NDArray, counts: NDArray) -> tuple[NDArray, NDArray]:
    """The time per count between successive count changes of one joint [s], and how many
    counts each change moved. A change of several counts at once spreads its interval over
    them: at speed, or where encoder samples were lost on the way (seen through QEMU: up
    to 15 ms without a sample at 0.8 rad/s, where the raw intervals' spread read 0.5-0.8,
    as a stick), the joint is taken to have moved evenly in between, as the window
    balance integrates it."""
    at = np.flatnonzero(np.diff(counts) != 0) + 1
    steps = np.abs(counts[at] - counts[at - 1])[1:]
    return np.diff(t[at]) / np.maximum(steps, 1.0), steps


def interval_spread(intervals: NDArray, steps: NDArray) -> float:
    """The coefficient of variation of the time per count, each interval weighted by the
    counts it covers (infinite with fewer than three intervals). A steady slide sampled
    at a fixed period reads at most about 0.33 (intervals of one and two periods); a
    stick-slip reads well above :data:`STICK_SLIP_CV`."""
    if len(intervals) <= 2:
        return math.inf
    mean = float(np.average(intervals, weights=steps))
    return math.sqrt(float(np.average((intervals - mean) ** 2, weights=steps))) / mean


def _runs(record: Record, robot: RobotParams, model: ArmModel, rpc: float) -> list:
    out = []
    kt, ke = robot.motor.torque_per_volt, robot.motor.back_emf_v_s_rad
    for seg in (part for s in record.segments for part in s.with_companions()):
        if seg.kind != 'run' or math.isnan(seg.t_end):
            continue
        t0 = seg.t_start + (seg.duration_s - seg.window_s - RUN_TAIL_S)
        t1 = t0 + seg.window_s
        sel = (record.time >= t0 - 1e-9) & (record.time < t1 - 1e-9)
        if sel.sum() < 10:
            continue
        t, q = record.time[sel], record.position[sel]
        j = seg.joint
        counts = np.floor(q[:, j] / rpc)
        moved = counts[-1] - counts[0]
        intervals, steps = count_intervals(t, counts)
        cv = interval_spread(intervals, steps)
        tau_motor, velocity, g_mean, inertia = window_balance(
            t, count_centre(q, rpc), record.voltage[sel, j], j, model, kt, ke)
        friction = seg.direction * (tau_motor - g_mean - inertia)
        speed = seg.direction * velocity
        # sliding: the counts come steadily; a stop of several count intervals is a stick
        expected = rpc / max(abs(speed), 1e-12)
        longest = float(intervals.max()) if len(intervals) else math.inf
        steady = longest < STICK_FACTOR * expected + 2.0 * float(np.median(np.diff(t)))
        # saturated: slower than commanded with the bridge at its limit
        saturated = abs(speed) < 0.8 * seg.speed_rad_s and \
            float(np.abs(record.voltage[sel, j]).max()) >= 0.95 * robot.driver.supply_voltage_v
        attained = not saturated
        out.append(Run(j, seg.direction, float(speed), float(friction), cv, int(abs(moved)),
                       bool(cv < STICK_SLIP_CV and steady and abs(moved) >= 5),
                       bool(attained), float(seg.speed_rad_s)))
    return out


def fit_stribeck_side(speeds: NDArray, friction: NDArray, fs: float) -> tuple:
    """(Fc, Fv, vs, RMS residual [N m], standard deviation of vs [rad/s]) of
    ``F = Fc + (Fs - Fc) exp(-v/vs) + Fv v`` with Fs fixed, least squares on the residuals
    in N m (scipy). The deviation is the fit's own (residual variance times the inverse
    of J^T J at the solution); infinite where the runs do not determine vs (a dip so flat
    that Fc reached Fs, or fewer runs than parameters plus one)."""
    from scipy.optimize import least_squares
    v, f = np.asarray(speeds, float), np.asarray(friction, float)
    # vs at most a fifth of the fastest run: a Stribeck term that has not decayed within
    # the runs is a straight line there, the same as Fs with Fv, and on a flat dip such a
    # fit took Fc to a third of Fs (seen once in 13 plants)
    vs_max = max(float(v.max()) / VS_MAX_SHARE, 2e-5)
    # the first guess inside the bounds: a run can measure a negative friction, and the
    # median slow speed can lie outside vs's range
    fc0 = min(max(float(np.min(f)), 0.0), fs)
    vs0 = float(np.median(v[v < np.median(v)])) if len(v) > 3 else float(v.min())
    vs0 = min(max(vs0, 1e-4), 0.5 * vs_max)

    def residual(x):
        fc, fv, vs = x
        return fc + (fs - fc) * np.exp(-v / vs) + fv * v - f
    sol = least_squares(residual, [fc0, 0.1, vs0],
                        bounds=([0.0, 0.0, 1e-5], [fs, 10.0, vs_max]), x_scale='jac')
    rms = float(np.sqrt(np.mean(sol.fun ** 2)))
    vs_std = math.inf
    dof = len(v) - 3
    jtj = sol.jac.T @ sol.jac
    if dof > 0 and np.linalg.cond(jtj) < 1e12:
        variance = float(np.sum(sol.fun ** 2)) / dof
        vs_std = float(math.sqrt(max(0.0, variance * np.linalg.inv(jtj)[2, 2])))
    return (*(float(x) for x in sol.x), rms, vs_std)


def fit_stribeck_runs(runs: list, fs: float) -> tuple[float, float, float, list, float]:
    """(Fc, Fv, vs, the runs used, vs's standard deviation) of one side:
    :func:`fit_stribeck_side` on the runs at or above ``SLIDE_FROM_VS`` times the fitted
    vs. Below it a run slides by the encoder's count intervals, but its speed swings by
    tens of percent within a count (the friction's negative slope outruns the damping),
    so its mean friction is not eq. (42) at its mean speed (the curve is convex: the mean
    over a swinging speed lies above it; a stick lies off it).

    Such a set is found from each of the slower runs up (refitting until the set stops
    changing); of the sets found, the largest whose RMS residual is within
    ``FIT_RMS_SLACK`` of the best is taken (a set that keeps stick-slip runs can be
    consistent with a vs fitted too small to matter, but it fits worse)."""
    ordered = sorted(runs, key=lambda r: r.speed_rad_s)
    found = {}
    for k in range(max(1, len(ordered) - 3)):
        used = ordered[k:]
        for _ in range(len(ordered)):
            fc, fv, vs, rms, vs_std = fit_stribeck_side([r.speed_rad_s for r in used],
                                                        [r.friction_nm for r in used], fs)
            above = [r for r in ordered if r.speed_rad_s >= SLIDE_FROM_VS * vs]
            if len(above) < 4 or above == used:
                break
            used = above
        found.setdefault(tuple(id(r) for r in used), (rms, fc, fv, vs, used, vs_std))
    best = min(c[0] for c in found.values())
    good = [c for c in found.values() if c[0] <= FIT_RMS_SLACK * best + FIT_RMS_FLOOR_NM]
    rms, fc, fv, vs, used, vs_std = max(good, key=lambda c: (len(c[4]), -c[0]))
    return fc, fv, vs, used, vs_std


def analyze(record: Record, robot: RobotParams, plan: IdentificationPlan
            ) -> IdentificationResult:
    """The eight eq. (42) parameters per identified joint and the gravity parameters."""
    rpc = robot.encoder.rad_per_count
    probes, problems = _probes(record, robot, rpc, min(4, plan.breakaway_counts))
    joints = [j - 1 for j in plan.joints]
    nominal = ArmModel.from_params(robot.arm, robot.motor)
    step_nm = robot.motor.torque_per_volt * robot.driver.supply_voltage_v \
        / robot.driver.pwm_max_counts
    fs, theta, outliers = fit_breakaway(probes, step_nm)
    for p in outliers:
        problems.append(f'joint {p.joint + 1} {"up" if p.direction > 0 else "down"} probe at '
                        f'{math.degrees(p.pose_rad):+.1f} deg broke away off the others\' '
                        'fit by more than two duty steps: not used')
    fs = {j: fs.get(j, (math.nan, math.nan)) for j in joints}
    if not all(math.isfinite(x) for x in theta):
        problems.append('gravity: the probes do not determine both gravity parameters '
                        '(identify both joints)')
        theta = gravity_moments(nominal)
    model = gravity_model(robot, theta)
    runs = _runs(record, robot, model, rpc)
    friction = [None, None]
    unresolved: list[UnresolvedVs] = []
    for j in joints:
        sides = {}
        for side, direction, fs_side in (('pos', 1.0, fs[j][0]), ('neg', -1.0, fs[j][1])):
            mine = [r for r in runs if r.joint == j and r.direction == direction]
            good = [r for r in mine if r.sliding and r.attained]
            for r in mine:
                if not r.sliding:
                    problems.append(f'joint {j + 1} {side} run at '
                                    f'{r.commanded_rad_s:.4g} rad/s stuck and slipped '
                                    f'(count interval spread {r.interval_cv:.2f}): not used')
                elif not r.attained:
                    problems.append(f'joint {j + 1} {side} run at {r.commanded_rad_s:.4g} '
                                    f'rad/s moved at {r.speed_rad_s:.4g} rad/s (the motor '
                                    'could not follow: saturated?): not used')
            if not math.isfinite(fs_side) or len(good) < 4:
                problems.append(f'joint {j + 1} {side}: too few sliding runs '
                                f'({len(good)}) or no breakaway to fit eq. (42)')
                sides = None
                break
            fc, fv, vs, used, vs_std = fit_stribeck_runs(good, fs_side)
            if not vs_std <= VS_RESOLVED_REL * vs:
                unresolved.append(UnresolvedVs(j, side, vs, vs_std, fs_side - fc, fs_side))
                problems.append(unresolved[-1].text())
            for r in good:
                r.used = r in used
                if not r.used:
                    problems.append(f'joint {j + 1} {side} run at {r.commanded_rad_s:.4g} '
                                    f'rad/s is below {SLIDE_FROM_VS:g} x the fitted vs '
                                    f'({vs:.4g} rad/s): not used')
            sides.update({f'fs_{side}': fs_side, f'fc_{side}': fc, f'fv_{side}': fv,
                          f'vs_{side}': vs})
        if sides:
            try:
                friction[j] = StribeckParams(**sides)
            except ParameterError as err:
                problems.append(f'joint {j + 1}: {err}')
    return IdentificationResult(friction, theta, probes, runs, problems, unresolved)


def gravity_model(robot: RobotParams, theta: tuple) -> ArmModel:
    """The nominal arm model with its link masses scaled so that its gravity moments are
    ``theta`` (the friction analysis uses its gravity, and its inertia for the small
    acceleration term)."""
    from dataclasses import replace
    model = ArmModel.from_params(robot.arm, robot.motor)
    m2 = theta[1] / (model.g * model.lg2)
    m1 = (theta[0] / model.g - m2 * model.l1) / model.lg1
    return replace(model, m1=m1, m2=m2)


def arm_masses_for(robot: RobotParams, theta: tuple) -> dict:
    """Payload and elbow-motor masses (and, for an arm lighter than its nominal bars, the
    density) that give the nominal links the identified gravity moments ``theta``: the
    payload is what link 2's moment implies beyond the nominal bar, the elbow motor what
    link 1's implies beyond bar 1 and link 2. Statics determine two moments, not the
    masses themselves: with the links as nominal, these are the masses."""
    arm = robot.arm
    g = arm.gravity_m_s2
    bar2 = arm.bar_mass_kg(arm.link2_length_m)
    bar1 = arm.bar_mass_kg(arm.link1_length_m)
    l1, l2 = arm.link1_length_m, arm.link2_length_m
    density = arm.link_density_kg_m3
    payload = (theta[1] / g - bar2 * l2 / 2.0) / l2
    if payload < 0.0:
        # lighter than the bare nominal link 2: no payload, lighter links
        payload = 0.0
        density *= (theta[1] / g) / (bar2 * l2 / 2.0)
        bar1, bar2 = bar1 * density / arm.link_density_kg_m3, \
            bar2 * density / arm.link_density_kg_m3
    motor = (theta[0] / g - bar1 * l1 / 2.0 - (bar2 + payload) * l1) / l1
    if motor < 0.0:
        raise ParameterError('identified gravity', list(theta),
                             'is below what the nominal links alone give: check the arm '
                             'parameters (link lengths, density)')
    return {'payload_mass_kg': payload, 'elbow_motor_mass_kg': motor,
            'link_density_kg_m3': density}


def identified_robot(nominal: RobotParams, result: IdentificationResult) -> RobotParams:
    """The controller's model from the identification: the identified friction of every
    identified joint and arm masses that carry the identified gravity moments."""
    fr = nominal.friction
    joints = {}
    for j, name in enumerate(('joint1', 'joint2')):
        if result.friction[j] is not None:
            joints[name] = result.friction[j]
    robot = nominal.replace(friction=fr.replace(**joints))
    if all(math.isfinite(x) for x in result.gravity_nm):
        robot = robot.replace(arm=robot.arm.replace(**arm_masses_for(nominal,
                                                                      result.gravity_nm)))
    return robot


def compensator_curve(friction: StribeckParams, robot: RobotParams) -> StribeckParams:
    """Joint friction (N m, rad/s) as the compensator's eq. (42) curve: the voltage that
    moves the joint at a speed (friction and back-EMF together, as Table 2 is), through
    the paper's own conversions."""
    from twolink_core.control.controller import table_to_volts
    from twolink_core.model.params import PwmFrictionTable
    table = PwmFrictionTable.from_torque(friction, robot.motor, robot.driver)
    return table_to_volts(table, robot.driver.supply_voltage_v, robot.driver.pwm_max_counts)


def controller_section(robot: RobotParams, friction: bool = True,
                       gravity: bool = True) -> dict:
    """The ``/**/controller`` section of a parameter file that gives the controller this
    model: the compensator's curves from its friction (``friction``), its arm masses for
    the gravity feedforward (``gravity``); the plant and the other nodes keep theirs."""
    tree = robot.to_dict()
    keep, params = {}, {}
    if friction:
        keep['friction'] = {'joint1': tree['friction']['joint1'],
                            'joint2': tree['friction']['joint2']}
        params['controller'] = {'compensator': {
            name: compensator_curve(robot.friction.joint(j), robot).to_dict()
            for j, name in enumerate(('joint1', 'joint2'))}}
    if gravity:
        keep['arm'] = {k: tree['arm'][k] for k in ('link_density_kg_m3',
                                                   'elbow_motor_mass_kg', 'payload_mass_kg')}
    if keep:
        params['robot'] = keep
    return {'ros__parameters': params}
