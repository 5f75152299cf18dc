"""Friction laws: the static Stribeck map of eq. (42) and the LuGre dynamic model.

Sign convention (as robotics-toolbox's ``Link.friction`` documents its own): every
function here returns the friction *magnitude law* ``F(v)`` of eq. (42), positive for
v > 0. The torque that friction applies to the joint is ``-F(v)``; the compensator adds
``+F(v)`` to the command. At v = 0 the static map is set-valued (anything within the
breakaway band): :func:`stribeck` returns 0 there, and the plant resolves sticking with a
constraint (see :mod:`twolink_core.plant`). The exponent of the Stribeck term is 1, as in
eq. (42) (``exp(-|v|/vs)``).
"""
from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from twolink_core.params import StribeckParams


def stribeck(v: ArrayLike, p: StribeckParams) -> NDArray:
    """Eq. (42): ``(Fc + (Fs - Fc) exp(-|v|/vs)) sign(v) + Fv v``, per-direction sets."""
    v = np.asarray(v, dtype=float)
    pos = (p.fc_pos + (p.fs_pos - p.fc_pos) * np.exp(-v / p.vs_pos)) + p.fv_pos * v
    neg = -(p.fc_neg + (p.fs_neg - p.fc_neg) * np.exp(v / p.vs_neg)) + p.fv_neg * v
    return np.where(v > 0.0, pos, np.where(v < 0.0, neg, 0.0))


def stribeck_scalar(v: float, p: StribeckParams) -> float:
    """Scalar :func:`stribeck` (no numpy overhead; used on the plant's hot path)."""
    if v > 0.0:
        return p.fc_pos + (p.fs_pos - p.fc_pos) * math.exp(-v / p.vs_pos) + p.fv_pos * v
    if v < 0.0:
        return -(p.fc_neg + (p.fs_neg - p.fc_neg) * math.exp(v / p.vs_neg)) + p.fv_neg * v
    return 0.0


def stribeck_curve_magnitude(v: float, p: StribeckParams) -> float:
    """``g(v) = Fc + (Fs - Fc) exp(-|v|/vs)`` for the side of v (v = 0 gives the + side)."""
    if v >= 0.0:
        return p.fc_pos + (p.fs_pos - p.fc_pos) * math.exp(-v / p.vs_pos)
    return p.fc_neg + (p.fs_neg - p.fc_neg) * math.exp(v / p.vs_neg)


def lugre_rates(v: float, z: float, p: StribeckParams, sigma0: float,
                sigma1: float) -> tuple[float, float]:
    """LuGre (Canudas de Wit et al., 1995): bristle rate dz/dt and friction F.

    ``dz/dt = v - sigma0 |v| z / g(v)``, ``F = sigma0 z + sigma1 dz/dt + Fv v``, where
    ``g(v)`` is the Stribeck curve of eq. (42), so in steady sliding F equals eq. (42).
    """
    g = stribeck_curve_magnitude(v, p)
    fv = p.fv_pos if v >= 0.0 else p.fv_neg
    if g <= 0.0:                       # no dry friction: the bristles carry no load
        return 0.0, fv * v
    z_dot = v - sigma0 * abs(v) * z / g
    return z_dot, sigma0 * z + sigma1 * z_dot + fv * v
