"""Tracking figures, defined once for the batch, the studies and ``twolink analyze``.

The figures are accumulated sample by sample by the kernel's
:func:`~twolink_core.loop.kernel.accumulate_error` and
:func:`~twolink_core.loop.kernel.count_saturated` (inside the compiled batch loop, or over
recorded series by :func:`~twolink_core.loop.kernel.accumulate_series`) and turned into
figures here:

* ``rmse``: root mean square of |reference - position| over every plant step [rad];
* ``max_error``: its largest value [rad];
* ``final_error``: its mean over the final window [rad];
* ``saturation_fraction``: the share of control samples whose integer duty is at the
  bridge's limit (``robot.driver.pwm_max_counts``);
* ``final_position``: the angles at the last sample [rad].
"""
from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from twolink_core.loop import kernel


def tracking_figures(acc: NDArray, n_steps: int, n_final: int,
                     n_control: NDArray | int) -> dict[str, NDArray]:
    """Figures from accumulators ``acc`` (shape (..., len(METRIC_FIELDS), 2))."""
    acc = np.asarray(acc)
    n_control = np.maximum(1, np.asarray(n_control))[..., None]
    return {'rmse': np.sqrt(acc[..., kernel.M_SUM_SQ, :] / max(1, n_steps)),
            'max_error': acc[..., kernel.M_MAX, :].copy(),
            'final_error': acc[..., kernel.M_SUM_FINAL, :] / max(1, n_final),
            'saturation_fraction': acc[..., kernel.M_SATURATED, :] / n_control,
            'final_position': acc[..., kernel.M_FINAL_POSITION, :].copy()}


def series_figures(reference: NDArray, position: NDArray, pwm: NDArray, pwm_limit: int,
                   final_samples: int) -> dict[str, NDArray]:
    """Figures of recorded series: ``reference`` and ``position`` per plant step (rows),
    ``pwm`` per control sample [counts]; the final window is the last ``final_samples``
    steps. Rows with a missing reference (NaN, before the first) are left out."""
    reference = np.asarray(reference, dtype=float)
    position = np.asarray(position, dtype=float)
    keep = np.all(np.isfinite(reference), axis=1) & np.all(np.isfinite(position), axis=1)
    reference, position = np.ascontiguousarray(reference[keep]), \
        np.ascontiguousarray(position[keep])
    pwm = np.asarray(pwm, dtype=float).reshape(-1, 2)
    pwm = np.ascontiguousarray(pwm[np.all(np.isfinite(pwm), axis=1)])
    acc = np.zeros((len(kernel.METRIC_FIELDS), 2))
    n = reference.shape[0]
    final_from = max(0, n - final_samples)
    n_control = kernel.accumulate_series(reference, position, pwm, float(pwm_limit),
                                         final_from, acc)
    return tracking_figures(acc, n, n - final_from, n_control)
