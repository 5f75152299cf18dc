"""An external wrench at the tip of link 2 (a push, a hand, a spring scale), as the plant
feels it: joint torques ``tau = J(q)^T F`` (virtual work with the Jacobian of eq. 1-2),
plus a torque about the joint axes at both joints.

Two sources add up: the scripted push of the plant's configuration (``plant.push_*``: a
constant force from a start time for a duration, the same in the node graph and the
offline simulation), and ``tip_wrench`` messages, each in force from its stamp on (a stamp
in the future waits for that step; 0 or a stamp already passed takes the next step) until
the next one. Forces are in the base frame (x horizontal, y up, REP 103); the plane's
other components (force along z, torque about x and y) are carried by the bearings and
have no effect on the planar arm.
"""
from __future__ import annotations

import bisect
from dataclasses import dataclass
import math

from twolink_core.model.kinematics import jacobian
from twolink_core.timing.rates import NS_PER_S


@dataclass(frozen=True)
class TipWrench:
    """A planar wrench at the tip, in the base frame: force [N] and torque about z [N m]."""

    fx_n: float = 0.0
    fy_n: float = 0.0
    tz_nm: float = 0.0

    @property
    def zero(self) -> bool:
        return self.fx_n == 0.0 and self.fy_n == 0.0 and self.tz_nm == 0.0

    def plus(self, other: TipWrench) -> TipWrench:
        return TipWrench(self.fx_n + other.fx_n, self.fy_n + other.fy_n,
                         self.tz_nm + other.tz_nm)


NO_WRENCH = TipWrench()


def tip_joint_torques(q1: float, q2: float, l1: float, l2: float,
                      wrench: TipWrench) -> tuple[float, float]:
    """Joint torques [N m] of a tip wrench at joint angles ``q1``, ``q2``: ``J^T (fx, fy)``
    (:func:`~twolink_core.model.kinematics.jacobian`, eq. 1-2) plus ``tz`` at both joints
    (the tip's angle is ``q1 + q2``)."""
    if wrench.zero:
        return 0.0, 0.0
    jac = jacobian(q1, q2, l1, l2)
    return (float(jac[0, 0] * wrench.fx_n + jac[1, 0] * wrench.fy_n) + wrench.tz_nm,
            float(jac[0, 1] * wrench.fx_n + jac[1, 1] * wrench.fy_n) + wrench.tz_nm)


def wrench_problem(fx_n: float, fy_n: float, tz_nm: float, max_force_n: float
                   ) -> tuple[str, str] | None:
    """What is wrong with a tip wrench, as (component, reason), or None: every component
    finite, the force at most ``max_force_n`` (the arm's motors hold about 10 N at the
    tip)."""
    for name, value in (('force.x', fx_n), ('force.y', fy_n), ('torque.z', tz_nm)):
        if not math.isfinite(value):
            return name, f'not finite: {value}'
    size = math.hypot(fx_n, fy_n)
    if size > max_force_n:
        return 'force', (f'{size:.6g} N exceeds plant.max_tip_force_n '
                         f'({max_force_n:g} N)')
    return None


class TipLoad:
    """The wrench at the tip at each plant step: the scripted push plus the message in
    force (messages kept in stamp order, each replacing the one before from its stamp)."""

    def __init__(self, push: TipWrench = NO_WRENCH, push_start_s: float = 0.0,
                 push_duration_s: float = 0.0) -> None:
        self._push = push
        self._push_ns = (round(push_start_s * NS_PER_S),
                         round((push_start_s + push_duration_s) * NS_PER_S))
        self._stamps: list[int] = []           #: pending message stamps, ascending
        self._pending: list[TipWrench] = []
        self._message = NO_WRENCH               #: the message wrench in force

    @classmethod
    def from_config(cls, plant_cfg) -> TipLoad:
        """The scripted push of a :class:`~twolink_core.sim.simulation.PlantConfig`."""
        fx, fy = plant_cfg.push_force_n
        return cls(TipWrench(fx, fy), plant_cfg.push_start_s, plant_cfg.push_duration_s)

    @property
    def scripted(self) -> bool:
        """Whether a scripted push is configured."""
        return not self._push.zero and self._push_ns[1] > self._push_ns[0]

    def command(self, stamp_ns: int, wrench: TipWrench) -> None:
        """A ``tip_wrench`` message: in force from ``stamp_ns`` (graph time) on."""
        i = bisect.bisect_right(self._stamps, stamp_ns)
        self._stamps.insert(i, stamp_ns)
        self._pending.insert(i, wrench)

    def torques_at(self, stamp_ns: int, q1: float, q2: float, links_m: tuple
                   ) -> tuple[TipWrench, tuple[float, float]]:
        """The wrench over the step that starts at ``stamp_ns`` and its joint torques at
        ``(q1, q2)`` (``links_m``: the two link lengths), for the plant's step."""
        wrench = self.at(stamp_ns)
        return wrench, tip_joint_torques(q1, q2, *links_m, wrench)

    def at(self, stamp_ns: int) -> TipWrench:
        """The wrench over the plant step that starts at ``stamp_ns``."""
        while self._stamps and self._stamps[0] <= stamp_ns:
            self._stamps.pop(0)
            self._message = self._pending.pop(0)
        start, end = self._push_ns
        if start <= stamp_ns < end:
            return self._push.plus(self._message)
        return self._message
