"""The paper's friction bench (Section 4.1, the single-motor rig of Fig. 9): an open-loop
sinusoidal PWM on one joint, 0 on the other, one command per control step. The
PWM-velocity record it gives is what :mod:`twolink_analysis.friction_fit` fits to
eq. (42) (``twolink experiment friction-bench``); the ``pwm_sweep`` node sends it."""
from __future__ import annotations

from dataclasses import dataclass
import math

from twolink_core.config import Config
from twolink_core.config import spec


@dataclass(frozen=True)
class BenchConfig(Config):
    """The sweep: ``amplitude_counts sin(2 pi frequency_hz t)`` on ``joint``."""

    joint: int = spec(1, 'The joint driven (1 or 2); the other is commanded 0', lo=1, hi=2)
    amplitude_counts: float = spec(255.0, 'Amplitude of the PWM sinusoid', lo=0.0, hi=255.0,
                                   unit='PWM counts')
    frequency_hz: float = spec(0.1, 'Frequency of the PWM sinusoid (0.1: one sweep up and '
                               'down in 10 s, as the paper\'s bench)', lo=0.0, lo_open=True,
                               unit='Hz')


def sweep_pwm(t_s: float, bench: BenchConfig) -> tuple[float, float]:
    """PWM counts for joints 1 and 2 at graph time ``t_s`` [s]."""
    pwm = bench.amplitude_counts * math.sin(2.0 * math.pi * bench.frequency_hz * t_s)
    return (pwm, 0.0) if bench.joint == 1 else (0.0, pwm)
