"""Tip targets and tip paths: straight lines of the tip in the base frame's x-y plane,
followed through the inverse kinematics of eq. (3)-(7) on one elbow branch (the paper's
future work: "as per the tracking point and its inverse kinematics").

Each segment runs from rest to rest along a straight line, timed by the quintic
``s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5`` (the one the ``move`` trajectory uses): the
tip's position, velocity and acceleration along the line become joint references through
:func:`twolink_core.model.kinematics.inverse` and :func:`~twolink_core.model.kinematics.
joint_rates`. A segment without a time takes the shortest duration that keeps the tip's
peak speed (1.875 x the mean speed of the quintic) at ``tip_speed_m_s`` and every joint
within ``velocity_limit_rad_s``.

:class:`TipPath` plans the whole path at once and refuses, naming the point: a frame
other than the URDF's ``base_link`` (or empty), a ``z`` off the plane, a point out of
reach, a line that comes within ``tip_singular_margin`` (of ``|sin q2|``) of a singular
pose (the arm straight or folded back, where the elbow branch flips), angles beyond
``position_limit_rad``, joint speeds beyond ``velocity_limit_rad_s`` for a timed point,
times that do not increase. The trajectory generator then keeps the reference it had
("the arm held"). A planned path has :class:`~twolink_core.control.point_trajectory.
PointTrajectory`'s interface (``start_s``, ``end_s``, ``kind``, ``sample``).

The path starts where the reference is when it arrives, at rest: a reference still moving
then (a step's transient, a sinusoid) is stopped there, its velocity jumping to 0.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
import math

from twolink_core.control.trajectory import ReferenceSample
from twolink_core.errors import InputError
from twolink_core.loop import kernel
from twolink_core.model import kinematics

#: The frame tip targets are given in: the URDF's root link, at joint 1 (x horizontal,
#: y up); an empty frame_id means it too.
BASE_FRAME = 'base_link'
#: How far off the arm's plane a point may lie [m] (rounding of a tool's z = 0).
PLANE_TOLERANCE_M = 1e-6
#: The quintic's peak rate over its mean rate (ds/dtau at tau = 1/2).
QUINTIC_PEAK = 1.875
#: Samples per segment of the plan's checks (reach, singularity, limits).
CHECK_SAMPLES = 200
#: The shortest segment [s] (a target at the current tip still takes this).
MIN_SEGMENT_S = 0.05
ELBOWS = ('keep', kinematics.ELBOW_UP, kinematics.ELBOW_DOWN)


@dataclass(frozen=True)
class TipLimits:
    """What a planned path must keep to (the trajectory generator's parameters)."""

    speed_m_s: float                 #: peak tip speed of an untimed segment
    singular_margin: float           #: the least |sin q2| along the path
    position_limit_rad: float        #: |q| of either joint
    velocity_limit_rad_s: float      #: |qd| of either joint


@dataclass(frozen=True)
class TipWaypoint:
    """One point of a tip path in the base frame [m]; ``time_s``: the graph time it is
    reached at, or None (timed by the speed limit); ``name``: what a refusal calls it
    (default: the path's field, indexed when there are several points)."""

    x_m: float
    y_m: float
    time_s: float | None = None
    name: str = ''


def validate_point(frame_id: str, x: float, y: float, z: float, frame_field: str,
                   point_field: str) -> None:
    """Refuse a point not in the arm's plane of the base frame, naming the message's
    field (``frame_field`` for the frame, ``point_field`` for the coordinates)."""
    if frame_id not in ('', BASE_FRAME):
        raise InputError(f'{frame_field}: {frame_id!r}: tip targets are in '
                         f'{BASE_FRAME!r} (the URDF\'s base), or empty for it')
    for name, value in (('x', x), ('y', y), ('z', z)):
        if not math.isfinite(value):
            raise InputError(f'{point_field}.{name}: not finite: {value}')
    if abs(z) > PLANE_TOLERANCE_M:
        raise InputError(f'{point_field}.z: {z:.6g} m: the arm moves in the x-y plane of '
                         f'{BASE_FRAME} (z = 0)')


def elbow_of(q2: float) -> str:
    """The branch a pose is on: :func:`kinematics.inverse`'s ``'up'`` takes sin q2 < 0."""
    return kinematics.ELBOW_UP if math.sin(q2) < 0.0 else kinematics.ELBOW_DOWN


def _unwrap(angle: float, near: float) -> float:
    """``angle`` + 2 pi k nearest ``near``."""
    return angle + 2.0 * math.pi * round((near - angle) / (2.0 * math.pi))


class _Line:
    """One rest-to-rest straight segment from ``a`` to ``b`` over ``t0 .. t0 + span``."""

    def __init__(self, a: tuple, b: tuple, t0: float, span: float) -> None:
        self.a, self.b, self.t0, self.span = a, b, t0, span
        self.q1_grid: list[float] = []       # unwrapped q1 at CHECK_SAMPLES + 1 points

    def tip(self, t: float) -> tuple:
        """Tip position, velocity and acceleration at ``t`` (each (x, y))."""
        s, ds, dds = kernel.quintic((t - self.t0) / self.span)
        dx, dy = self.b[0] - self.a[0], self.b[1] - self.a[1]
        v, acc = ds / self.span, dds / self.span ** 2
        return ((self.a[0] + dx * s, self.a[1] + dy * s), (dx * v, dy * v),
                (dx * acc, dy * acc))


class TipPath:
    """Straight tip segments through ``waypoints`` from the reference ``start`` at
    ``start_s``, on the elbow branch ``elbow`` ('keep': the start pose's), for an arm of
    link lengths ``l1``, ``l2`` [m]; refused with :class:`InputError` naming ``field``."""

    kind = 'tip path'

    def __init__(self, start_s: float, start: ReferenceSample,
                 waypoints: Sequence[TipWaypoint], l1: float, l2: float, elbow: str,
                 limits: TipLimits, field: str = 'tip_target') -> None:
        if not waypoints:
            raise InputError(f'{field}: no point')
        if elbow not in ELBOWS:
            raise InputError(f'{field}: elbow {elbow!r} must be one of {ELBOWS}')
        self.start_s, self.l1, self.l2, self.limits = start_s, l1, l2, limits
        q_start = start.position
        here = elbow_of(q_start[1])
        self.elbow = here if elbow == 'keep' else elbow
        if self.elbow != here:
            raise InputError(f'{field}: elbow {self.elbow!r} asked, the arm is elbow '
                             f'{here!r}: changing branch passes through the straight arm '
                             '(singular); send a joint_trajectory to change it')
        x0, y0 = kinematics.forward(q_start[0], q_start[1], l1, l2)
        point = (float(x0), float(y0))
        self._q_start = q_start
        # q2 stays on one side of 0 and pi along the path (the singular margin), so one
        # turn offset keeps it continuous with the start (whose q2 may lie past +-pi)
        self._q2_turns = 2.0 * math.pi * round(
            (q_start[1] - kinematics.inverse(*point, l1, l2, self.elbow)[1]) / (2.0 * math.pi))
        self._lines: list[_Line] = []
        t = start_s
        for k, wp in enumerate(waypoints):
            where = wp.name or (f'{field}.poses[{k}]' if len(waypoints) > 1 else field)
            target = (wp.x_m, wp.y_m)
            check = kinematics.reachability(*target, l1, l2)
            if not check.reachable:
                raise InputError(f'{where}: ({wp.x_m:.4g}, {wp.y_m:.4g}) m {check.reason}')
            length = math.hypot(target[0] - point[0], target[1] - point[1])
            if wp.time_s is not None:
                span = wp.time_s - t
                if not span > 0.0:
                    raise InputError(f'{where}: reached at {wp.time_s:.6g} s, not after '
                                     f'{t:.6g} s (the previous point or now)')
            else:
                span = max(MIN_SEGMENT_S, QUINTIC_PEAK * length / limits.speed_m_s)
            line = _Line(point, target, t, span)
            peak = self._check(line, where, q_near=self._q_end())
            if peak > limits.velocity_limit_rad_s:
                if wp.time_s is not None:
                    raise InputError(f'{where}: a joint would move at {peak:.4g} rad/s, '
                                     f'beyond the limit {limits.velocity_limit_rad_s:.4g} '
                                     'rad/s: reach it later')
                # the speed limit's duration is too short for a joint: slower, same line
                line = _Line(point, target, t, span * peak / limits.velocity_limit_rad_s
                             * 1.001)
                self._check(line, where, q_near=self._q_end())
            self._lines.append(line)
            t, point = line.t0 + line.span, target
        self.end_s = t

    def _q_end(self) -> tuple:
        if not self._lines:
            return self._q_start
        last = self._lines[-1]
        return self._joints(last, last.t0 + last.span)[0]

    def _check_geometry(self, line: _Line, where: str) -> None:
        """The whole line within reach and off the singular poses, exactly: along a line
        the distance r from the base is largest at an end and smallest at the foot of the
        perpendicular, and |sin q2| depends on r alone (cos q2 = (r^2 - l1^2 - l2^2) /
        (2 l1 l2), eq. 5), so the two extremes decide."""
        (ax, ay), (bx, by) = line.a, line.b
        dx, dy = bx - ax, by - ay
        dd = dx * dx + dy * dy
        u = min(1.0, max(0.0, -(ax * dx + ay * dy) / dd)) if dd > 0.0 else 0.0
        foot = (ax + u * dx, ay + u * dy)
        far = max((line.a, line.b), key=lambda p: math.hypot(*p))
        l1, l2 = self.l1, self.l2
        r_near, r_far = math.hypot(*foot), math.hypot(*far)
        r_min = abs(l1 - l2)
        if r_near < r_min - 1e-12:
            raise InputError(f'{where}: the line passes ({foot[0]:.4g}, {foot[1]:.4g}) m, '
                             f'nearer the base than the arm reaches ({r_near:.4g} m < '
                             f'{r_min:.4g} m)')
        bound = math.sqrt(1.0 - self.limits.singular_margin ** 2)
        for point, r, shape, beyond in ((far, r_far, 'straight', 1.0),
                                        (foot, r_near, 'folded', -1.0)):
            c2 = min(1.0, max(-1.0, (r * r - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)))
            if beyond * c2 > bound:
                raise InputError(f'{where}: the line passes ({point[0]:.4g}, {point[1]:.4g}) '
                                 f'm, where the arm is {shape} (|sin q2| = '
                                 f'{math.sqrt(1.0 - c2 * c2):.3g} < '
                                 f'{self.limits.singular_margin:g}, singular)')

    def _check(self, line: _Line, where: str, q_near: tuple) -> float:
        """``line`` within reach, off the singular poses (:meth:`_check_geometry`) and,
        at every check sample, within the angle limits (its unwrapped q1 kept for
        :meth:`sample`); the peak joint speed over the samples."""
        self._check_geometry(line, where)
        lim = self.limits
        line.q1_grid = []
        q1_prev = q_near[0]
        peak = 0.0
        for i in range(CHECK_SAMPLES + 1):
            t = line.t0 + line.span * i / CHECK_SAMPLES
            (x, y), v, acc = line.tip(t)
            q1, q2 = kinematics.inverse(x, y, self.l1, self.l2, self.elbow)
            q1, q2 = _unwrap(q1, q1_prev), q2 + self._q2_turns
            q1_prev = q1
            line.q1_grid.append(q1)
            for j, q in enumerate((q1, q2)):
                if abs(q) > lim.position_limit_rad:
                    raise InputError(f'{where}: joint{j + 1} would reach {q:.4g} rad, beyond '
                                     f'+-{lim.position_limit_rad:.4g} rad')
            qd, _ = kinematics.joint_rates(q1, q2, *v, *acc, self.l1, self.l2)
            peak = max(peak, abs(qd[0]), abs(qd[1]))
        return peak

    def _joints(self, line: _Line, t: float) -> tuple:
        (x, y), v, acc = line.tip(t)
        q1, q2 = kinematics.inverse(x, y, self.l1, self.l2, self.elbow)
        tau = min(1.0, max(0.0, (t - line.t0) / line.span))
        q1, q2 = _unwrap(q1, line.q1_grid[round(tau * CHECK_SAMPLES)]), q2 + self._q2_turns
        qd, qdd = kinematics.joint_rates(q1, q2, *v, *acc, self.l1, self.l2)
        return (q1, q2), qd, qdd

    def sample(self, t: float) -> ReferenceSample:
        """The reference at ``t`` [s]: the segment in force, or the last point at rest."""
        line = self._lines[-1]
        for candidate in self._lines:
            if t < candidate.t0 + candidate.span:
                line = candidate
                break
        q, qd, qdd = self._joints(line, min(t, line.t0 + line.span))
        if t >= line.t0 + line.span:
            qd, qdd = (0.0, 0.0), (0.0, 0.0)
        return ReferenceSample(t, q, qd, qdd)

    def tip_at(self, t: float) -> tuple[float, float]:
        """Where the path puts the tip at ``t`` [m] (the line, not the IK's round trip)."""
        line = next((c for c in self._lines if t < c.t0 + c.span), self._lines[-1])
        return line.tip(min(t, line.t0 + line.span))[0]
