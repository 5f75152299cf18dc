"""Friction laws: the static Stribeck map of eq. (42) and the LuGre dynamic model.

Sign convention (as robotics-toolbox's ``Link.friction`` documents its own): every
function here returns the friction *magnitude law* ``F(v)`` of eq. (42), positive for
v > 0. The torque that friction applies to the joint is ``-F(v)``; the compensator adds
``+F(v)`` to the command. At v = 0 the static map is set-valued (anything within the
breakaway band): :func:`stribeck` returns 0 there, and the plant resolves sticking with a
constraint (see :mod:`twolink_core.model.plant`). The exponent of the Stribeck term is 1, as in
eq. (42) (``exp(-|v|/vs)``).
"""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike
from numpy.typing import NDArray

from twolink_core.loop import kernel
from twolink_core.model.params import StribeckParams


def stribeck(v: ArrayLike, p: StribeckParams) -> NDArray:
    """Eq. (42) over an array of velocities (:func:`twolink_core.loop.kernel.stribeck` at each)."""
    row = kernel.stribeck_row(p)
    v = np.asarray(v, dtype=float)
    return np.vectorize(lambda x: kernel.stribeck(x, row), otypes=[float])(v)


def stribeck_scalar(v: float, p: StribeckParams) -> float:
    """Eq. (42) at one velocity (:func:`twolink_core.loop.kernel.stribeck`)."""
    return kernel.stribeck(v, p.row)


def stribeck_curve_magnitude(v: float, p: StribeckParams) -> float:
    """``g(v) = Fc + (Fs - Fc) exp(-|v|/vs)`` for the side of v (v = 0 gives the + side)."""
    return kernel.stribeck_magnitude(v, p.row)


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
