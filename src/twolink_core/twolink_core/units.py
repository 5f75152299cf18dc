"""The one place where the paper's units meet SI.

Inside twolink everything is SI with angles in radians (REP 103). The paper uses degrees,
PWM duty counts 0-255 on a 12 V L298N bridge, and per-sample PID sums. These helpers are
the only conversions between the two; nodes call them only at the edges (parameters given
in paper units, the PWM topic, the analysis report).
"""
from __future__ import annotations

import math

RAD_PER_DEG = math.pi / 180.0
DEG_PER_RAD = 180.0 / math.pi
RPM_TO_RAD_S = 2.0 * math.pi / 60.0


def deg(value_rad: float) -> float:
    """Radians to degrees."""
    return value_rad * DEG_PER_RAD


def rad(value_deg: float) -> float:
    """Degrees to radians."""
    return value_deg * RAD_PER_DEG


def volts_per_count(supply_voltage_v: float, pwm_max_counts: int) -> float:
    """Average bridge output voltage per PWM duty count (L298N: duty/255 of the supply)."""
    return supply_voltage_v / pwm_max_counts


def pwm_to_voltage(pwm_counts: float, supply_voltage_v: float, pwm_max_counts: int) -> float:
    """Average output voltage of a PWM bridge for a signed duty in counts (no clamping)."""
    return pwm_counts * volts_per_count(supply_voltage_v, pwm_max_counts)


def voltage_to_pwm(voltage_v: float, supply_voltage_v: float, pwm_max_counts: int) -> float:
    """Signed PWM duty in counts that gives a mean voltage (no clamping, not rounded)."""
    return voltage_v / volts_per_count(supply_voltage_v, pwm_max_counts)
