"""Identify eq. (42) from a PWM sweep, as section 4.1 does (PWM against encoder velocity).

Per direction:

* **Fs** is the PWM at breakaway (the paper reads it off the vertical peak of Fig. 11).
  The encoder shows the motion only once the angle has moved a count, tens of
  milliseconds after breakaway while the PWM keeps rising; from rest the angle grows as
  ``a (t - tb)^2 / 2``, so sqrt(counts) is linear in t: the times of the first and the
  fourth count fix that line, its root is the breakaway instant tb, and Fs is the PWM
  at tb.
* **Fc, Fv** come from a least-squares fit of ``PWM = Fc + Fv |v| + K a`` on sliding
  samples; the acceleration regressor ``K a`` absorbs the inertia that a sinusoidal sweep
  adds (it would bias Fc by tens of counts otherwise).
* **vs** is not identifiable from such a sweep and is reported as NaN: under open-loop
  PWM the Stribeck branch has a negative slope and is unstable (the joint jumps from rest
  onto the Coulomb branch), and the encoder resolves 5.5 deg/s over 10 ms against
  vs = 1.8 deg/s. Identifying it needs closed-loop velocity control at those speeds.

Units are the paper's: PWM counts and deg/s.
"""
from __future__ import annotations

from dataclasses import asdict
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from twolink_core.ident.fit import breakaway_time

#: The second encoder count used to extrapolate back to the breakaway instant.
BREAKAWAY_COUNT = 4


@dataclass
class SideFit:
    """Fitted eq. (42) parameters for one direction, with the samples used."""

    fs: float
    fc: float
    fv: float
    vs: float
    samples: int
    inertia_counts_per_deg_s2: float


def _smooth(x: NDArray, n: int) -> NDArray:
    kernel = np.ones(n) / n
    return np.convolve(x, kernel, mode='same')


def breakaway_pwm(t: NDArray, pwm: NDArray, q_counts: NDArray, sign: float) -> list[float]:
    """PWM at each breakaway from standstill in direction ``sign`` (see the module text)."""
    s = sign
    dq = np.diff(q_counts)
    out = []
    k = 1
    n = len(q_counts)
    while k < n - 1:
        # standing still for at least 50 samples, then the first count in this direction
        if s * dq[k] > 0 and k >= 50 and np.all(dq[k - 50:k] == 0):
            base = q_counts[k]
            times = []
            for count in range(1, BREAKAWAY_COUNT + 1):
                hit = np.nonzero(s * (q_counts[k:] - base) >= count)[0]
                if not len(hit):
                    break
                times.append(t[k + hit[0]])
            if len(times) < BREAKAWAY_COUNT:
                break
            tb = breakaway_time(np.array(times), np.arange(1, BREAKAWAY_COUNT + 1),
                                BREAKAWAY_COUNT)
            if tb > t[0]:
                out.append(float(s * np.interp(tb, t, pwm)))
            k = int(np.searchsorted(t, times[-1]))
        k += 1
    return [v for v in out if v > 0]


def fit_side(t: NDArray, pwm: NDArray, v: NDArray, sign: float, q_counts: NDArray,
             min_speed_deg_s: float = 20.0) -> SideFit:
    """Fit one direction (``sign`` +1 or -1) from time, PWM [counts], velocity [deg/s]
    and the encoder angle in counts."""
    s = sign
    dt = float(np.median(np.diff(t)))
    acc = np.gradient(_smooth(v, max(1, int(0.02 / dt))), t)
    fs_values = breakaway_pwm(t, pwm, q_counts, s)
    fs = float(np.median(fs_values)) if fs_values else float('nan')
    sel = (s * v > min_speed_deg_s) & np.isfinite(acc)
    a_mat = np.column_stack([np.ones(sel.sum()), s * v[sel], s * acc[sel]])
    coef, *_ = np.linalg.lstsq(a_mat, s * pwm[sel], rcond=None)
    fc, fv, k_inertia = (float(c) for c in coef)
    return SideFit(fs, fc, fv, float('nan'), int(sel.sum()), k_inertia)


def fit_eq42(t: NDArray, pwm: NDArray, v_deg_s: NDArray,
             q_counts: NDArray) -> dict[str, SideFit]:
    """Both directions: {'pos': SideFit, 'neg': SideFit}."""
    return {'pos': fit_side(t, pwm, v_deg_s, 1.0, q_counts),
            'neg': fit_side(t, pwm, v_deg_s, -1.0, q_counts)}


def as_table(fit: dict[str, SideFit]) -> dict[str, float]:
    """Flat Table-2-style mapping (fs_pos, fc_pos, ..., vs_neg)."""
    out = {}
    for side, f in fit.items():
        for name in ('fs', 'fc', 'fv', 'vs'):
            out[f'{name}_{side}'] = getattr(f, name)
    return out


def side_dicts(fit: dict[str, SideFit]) -> dict:
    """JSON-ready form."""
    return {side: asdict(f) for side, f in fit.items()}
