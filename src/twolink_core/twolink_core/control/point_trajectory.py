"""Trajectories given as points (trajectory_msgs/JointTrajectory), interpolated the way
ros2_controllers' joint_trajectory_controller does (no ROS here; the trajectory node
converts the message).

Between two points a segment is quintic when both carry accelerations, cubic when both
carry velocities, linear otherwise (positions only). The first segment runs from the
reference in force when the trajectory starts (its position, velocity, acceleration) to
the first point; after the last point the reference holds it, at rest. Times are
``time_from_start`` after the start time.

:func:`validate` refuses, naming the field: joints other than the arm's (or missing, or
repeated), no points, times that are not finite or not strictly increasing or negative,
non-finite values, array lengths that do not match the joints, a mix of points with and
without velocities or accelerations, positions beyond ``position_limit_rad``, velocities
beyond ``velocity_limit_rad_s``.
"""
from __future__ import annotations

import bisect
from collections.abc import Sequence
from dataclasses import dataclass
import math

from twolink_core.control.trajectory import ReferenceSample
from twolink_core.errors import InputError


@dataclass(frozen=True)
class TrajectoryPoint:
    """One point, in the arm's joint order; velocities/accelerations may be absent."""

    time_s: float
    positions: tuple[float, float]
    velocities: tuple[float, float] | None = None
    accelerations: tuple[float, float] | None = None


def validate(joint_names: Sequence[str], points: Sequence[dict], arm_joints: Sequence[str],
             position_limit_rad: float, velocity_limit_rad_s: float,
             field: str = 'joint_trajectory') -> list[TrajectoryPoint]:
    """Points (as dicts of ``time_s``, ``positions``, ``velocities``, ``accelerations``
    in the message's joint order) checked and put in the arm's joint order."""
    names = list(joint_names)
    unknown = [n for n in names if n not in arm_joints]
    if unknown:
        raise InputError(f'{field}.joint_names: unknown joint(s) {unknown} (the arm has '
                         f'{list(arm_joints)})')
    if sorted(names) != sorted(arm_joints):
        raise InputError(f'{field}.joint_names: {names} must name each of '
                         f'{list(arm_joints)} once')
    if not points:
        raise InputError(f'{field}.points: empty')
    order = [names.index(j) for j in arm_joints]
    out: list[TrajectoryPoint] = []
    kinds = set()
    for k, p in enumerate(points):
        where = f'{field}.points[{k}]'
        t = p['time_s']
        if not math.isfinite(t) or t < 0.0:
            raise InputError(f'{where}.time_from_start: {t} s must be finite and >= 0')
        if out and t <= out[-1].time_s:
            raise InputError(f'{where}.time_from_start: {t} s is not after the previous '
                             f'point ({out[-1].time_s} s)')
        arrays = {}
        for name in ('positions', 'velocities', 'accelerations'):
            values = list(p.get(name) or ())
            if name == 'positions' and not values:
                raise InputError(f'{where}.positions: empty')
            if values and len(values) != len(names):
                raise InputError(f'{where}.{name}: {len(values)} values for '
                                 f'{len(names)} joints')
            if any(not math.isfinite(v) for v in values):
                raise InputError(f'{where}.{name}: not finite: {values}')
            arrays[name] = tuple(values[i] for i in order) if values else None
        for j, q in enumerate(arrays['positions']):
            if abs(q) > position_limit_rad:
                raise InputError(f'{where}.positions: {arm_joints[j]} at {q:.6g} rad is '
                                 f'beyond the limit +-{position_limit_rad:.6g} rad')
        for j, v in enumerate(arrays['velocities'] or ()):
            if abs(v) > velocity_limit_rad_s:
                raise InputError(f'{where}.velocities: {arm_joints[j]} at {v:.6g} rad/s is '
                                 f'beyond the limit +-{velocity_limit_rad_s:.6g} rad/s')
        kinds.add((arrays['velocities'] is not None, arrays['accelerations'] is not None))
        out.append(TrajectoryPoint(float(t), arrays['positions'], arrays['velocities'],
                                   arrays['accelerations']))
    if len(kinds) > 1:
        raise InputError(f'{field}.points: some points have velocities or accelerations and '
                         'others not (give them on every point or on none)')
    return out


def segment_at(t, span, a: tuple, b: tuple, kind: str) -> tuple:
    """Position, velocity, acceleration at ``t`` in [0, span] of one joint's segment from
    state ``a`` = (q, v, acc) to ``b`` (arithmetic only: numpy arrays work elementwise;
    the firmware's tl_ref_between and the analysis use the quintic)."""
    q0, v0, a0 = a
    q1, v1, a1 = b
    if kind == 'linear':
        slope = (q1 - q0) / span
        return q0 + slope * t, slope, 0.0
    if kind == 'cubic':
        c2 = (3.0 * (q1 - q0) - (2.0 * v0 + v1) * span) / span ** 2
        c3 = (2.0 * (q0 - q1) + (v0 + v1) * span) / span ** 3
        return (q0 + v0 * t + c2 * t ** 2 + c3 * t ** 3, v0 + 2.0 * c2 * t + 3.0 * c3 * t ** 2,
                2.0 * c2 + 6.0 * c3 * t)
    h = q1 - q0
    s = span
    c3 = (20.0 * h - (8.0 * v1 + 12.0 * v0) * s - (3.0 * a0 - a1) * s ** 2) / (2.0 * s ** 3)
    c4 = (-30.0 * h + (14.0 * v1 + 16.0 * v0) * s + (3.0 * a0 - 2.0 * a1) * s ** 2) / \
        (2.0 * s ** 4)
    c5 = (12.0 * h - 6.0 * (v1 + v0) * s - (a0 - a1) * s ** 2) / (2.0 * s ** 5)
    return (q0 + v0 * t + 0.5 * a0 * t ** 2 + c3 * t ** 3 + c4 * t ** 4 + c5 * t ** 5,
            v0 + a0 * t + 3.0 * c3 * t ** 2 + 4.0 * c4 * t ** 3 + 5.0 * c5 * t ** 4,
            a0 + 6.0 * c3 * t + 12.0 * c4 * t ** 2 + 20.0 * c5 * t ** 3)


class PointTrajectory:
    """A validated point list started at ``start_s`` from the reference ``start``."""

    def __init__(self, start_s: float, start: ReferenceSample,
                 points: Sequence[TrajectoryPoint]) -> None:
        self.start_s = start_s
        first = points[0]
        self.kind = ('quintic' if first.accelerations is not None else
                     'cubic' if first.velocities is not None else 'linear')
        zero = (0.0, 0.0)
        self._knots = [(0.0, start.position, start.velocity, start.acceleration)]
        for p in points:
            self._knots.append((p.time_s, p.positions, p.velocities or zero,
                                p.accelerations or zero))
        self._times = [knot[0] for knot in self._knots]
        self.end_s = start_s + points[-1].time_s

    def sample(self, t: float) -> ReferenceSample:
        """The reference at time ``t`` [s]: before the start, the start state; after the
        end, the last point at rest."""
        tau = t - self.start_s
        knots = self._knots
        if tau >= knots[-1][0]:
            last = knots[-1]
            return ReferenceSample(t, tuple(last[1]), (0.0, 0.0), (0.0, 0.0))
        # the last knot at or before tau (a search: a long trajectory is sampled at every
        # reference step, and a scan from its start cost the trajectory node a core)
        k = max(bisect.bisect_right(self._times, tau) - 1, 0)
        t0, q0, v0, a0 = knots[k]
        t1, q1, v1, a1 = knots[k + 1]
        if tau < 0.0 or t1 <= t0:
            return ReferenceSample(t, tuple(q0), tuple(v0), tuple(a0))
        kind = self.kind
        out = [segment_at(tau - t0, t1 - t0, (q0[j], v0[j], a0[j]), (q1[j], v1[j], a1[j]),
                        kind) for j in (0, 1)]
        return ReferenceSample(t, (out[0][0], out[1][0]), (out[0][1], out[1][1]),
                               (out[0][2], out[1][2]))
