"""Planar two-link kinematics (paper section 2, eq. 1-7).

Conventions (REP 103): the arm moves in the x-y plane of the base frame, x horizontal,
y up; both joint axes are +z, so counter-clockwise is positive. q1 is link 1's angle from
+x, q2 is link 2's angle relative to link 1. All functions accept scalars or numpy arrays
(broadcast element-wise) and work in metres and radians.
"""
from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np
from numpy.typing import ArrayLike
from numpy.typing import NDArray

from twolink_core.errors import UnreachableError

ELBOW_UP = 'up'
ELBOW_DOWN = 'down'


def forward(q1: ArrayLike, q2: ArrayLike, l1: float, l2: float) -> tuple[NDArray, NDArray]:
    """Tip position (x, y) from joint angles, eq. (1)-(2)."""
    q1, q2 = np.asarray(q1, float), np.asarray(q2, float)
    x = l1 * np.cos(q1) + l2 * np.cos(q1 + q2)
    y = l1 * np.sin(q1) + l2 * np.sin(q1 + q2)
    return x, y


def jacobian(q1: float, q2: float, l1: float, l2: float) -> NDArray:
    """2x2 Jacobian d(x, y)/d(q1, q2) of :func:`forward`."""
    s1, c1 = np.sin(q1), np.cos(q1)
    s12, c12 = np.sin(q1 + q2), np.cos(q1 + q2)
    return np.array([[-l1 * s1 - l2 * s12, -l2 * s12],
                     [l1 * c1 + l2 * c12, l2 * c12]])


def joint_rates(q1: float, q2: float, xd: float, yd: float, xdd: float, ydd: float,
                l1: float, l2: float) -> tuple[tuple[float, float], tuple[float, float]]:
    """Joint velocities and accelerations that move the tip at (xd, yd) with acceleration
    (xdd, ydd) from pose (q1, q2): ``qd = J^-1 pd`` and ``qdd = J^-1 (pdd - Jd qd)``, the
    derivatives of eq. (1)-(2) (:func:`jacobian`); ``J`` must be regular (sin q2 != 0)."""
    s1, c1 = math.sin(q1), math.cos(q1)
    s12, c12 = math.sin(q1 + q2), math.cos(q1 + q2)
    a, b = -l1 * s1 - l2 * s12, -l2 * s12
    c, d = l1 * c1 + l2 * c12, l2 * c12
    det = a * d - b * c                              # = l1 l2 sin q2
    qd1, qd2 = (d * xd - b * yd) / det, (-c * xd + a * yd) / det
    w1, w12 = qd1 * qd1, (qd1 + qd2) ** 2
    rx = xdd + l1 * c1 * w1 + l2 * c12 * w12         # pdd - Jd qd
    ry = ydd + l1 * s1 * w1 + l2 * s12 * w12
    return (qd1, qd2), ((d * rx - b * ry) / det, (-c * rx + a * ry) / det)


@dataclass(frozen=True)
class Reachability:
    """Whether a point is reachable, and why not when it is not."""

    reachable: bool
    reason: str
    distance_m: float
    min_reach_m: float
    max_reach_m: float


def reachability(x: float, y: float, l1: float, l2: float, tol: float = 1e-12) -> Reachability:
    """Check that (x, y) lies in the annulus |l1 - l2| <= r <= l1 + l2."""
    r = float(np.hypot(x, y))
    r_min, r_max = abs(l1 - l2), l1 + l2
    if r > r_max + tol:
        reason = f'too far: distance {r:.6g} m > max reach {r_max:.6g} m'
    elif r < r_min - tol:
        reason = f'too near: distance {r:.6g} m < min reach {r_min:.6g} m'
    else:
        reason = 'reachable'
    return Reachability(reason == 'reachable', reason, r, r_min, r_max)


def inverse(x: float, y: float, l1: float, l2: float,
            elbow: str = ELBOW_UP) -> tuple[float, float]:
    """Joint angles reaching (x, y), eq. (3)-(7); raise :class:`UnreachableError` if none.

    ``elbow='up'`` takes the negative-sine branch of q2 (elbow above the line from the base
    to the tip for a point in front of the arm), ``'down'`` the positive one.
    """
    if elbow not in (ELBOW_UP, ELBOW_DOWN):
        raise ValueError(f"elbow={elbow!r}: must be 'up' or 'down'")
    check = reachability(x, y, l1, l2)
    if not check.reachable:
        raise UnreachableError(check.reason)
    c2 = (x * x + y * y - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)
    c2 = min(1.0, max(-1.0, c2))
    s2 = np.sqrt(1.0 - c2 * c2) * (-1.0 if elbow == ELBOW_UP else 1.0)
    q2 = float(np.arctan2(s2, c2))
    k1 = l1 + l2 * c2                     # eq. (6)
    k2 = l2 * s2                          # eq. (7)
    q1 = float(np.arctan2(y, x) - np.arctan2(k2, k1))  # eq. (4)
    q1 = float(np.arctan2(np.sin(q1), np.cos(q1)))
    return q1, q2
