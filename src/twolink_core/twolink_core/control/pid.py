"""Discrete PID controller (eq. 41) with saturation and explicit anti-windup.

Modelled on control_toolbox's ``Pid``: the gains are one immutable value object swapped as
a whole (:meth:`Pid.set_gains`), the integral is stored already multiplied by Ki (so a
change of Ki causes no bump), the caller may supply the error rate (derivative on the
measured velocity: no derivative kick on reference steps), and the anti-windup strategy
is explicit. The arithmetic is the kernel's (:func:`twolink_core.loop.kernel.pid_update`).

Units: SI inside (error in rad, output in volts at the motor terminals). The paper's
Table 3 gains are in its own units - error in degrees, output in PWM counts, the integral
a per-sample sum and the derivative a per-sample difference - and :class:`PaperPidGains`
converts them to :class:`PidGains` for a given sample period and bridge.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
from typing import NamedTuple

from twolink_core.config import Config
from twolink_core.config import spec
from twolink_core.errors import ParameterError
from twolink_core.loop import kernel
from twolink_core.loop.codes import ANTI_WINDUP
from twolink_core.model.params import DriverParams
from twolink_core.units import DEG_PER_RAD

# Table 3 (Kp 10 counts/deg, Ki 0.05 and Kd 0.05 per sample) at the default 1 kHz control
# rate on the default bridge; PaperPidGains.to_si gives the same for any rate and bridge.
_COUNTS_PER_DEG_TO_V_PER_RAD = (DriverParams().supply_voltage_v / DriverParams().pwm_max_counts
                                * DEG_PER_RAD)
TABLE3_P = 10.0 * _COUNTS_PER_DEG_TO_V_PER_RAD
TABLE3_I_1KHZ = 0.05 * _COUNTS_PER_DEG_TO_V_PER_RAD / 1.0e-3
TABLE3_D_1KHZ = 0.05 * _COUNTS_PER_DEG_TO_V_PER_RAD * 1.0e-3


@dataclass(frozen=True)
class PidGains(Config):
    """SI PID gains, output limits and anti-windup strategy (control_toolbox names).

    Defaults: the paper's Table 3 at a 1 kHz sample rate (see :class:`PaperPidGains`).
    """

    p: float = spec(TABLE3_P, 'Proportional gain Kp', lo=0.0, hi=1.0e6, unit='V/rad')
    i: float = spec(TABLE3_I_1KHZ, 'Integral gain Ki', lo=0.0, hi=1.0e8, unit='V/(rad*s)')
    d: float = spec(TABLE3_D_1KHZ, 'Derivative gain Kd', lo=0.0, hi=1.0e6, unit='V*s/rad')
    u_clamp_max: float = spec(12.0, 'Upper output limit', lo=-1.0e6, hi=1.0e6, unit='V')
    u_clamp_min: float = spec(-12.0, 'Lower output limit', lo=-1.0e6, hi=1.0e6, unit='V')
    antiwindup_strategy: str = spec('back_calculation', 'Anti-windup strategy',
                                    choices=ANTI_WINDUP)
    tracking_time_constant: float = spec(0.0, 'Back-calculation time constant Tt; 0 picks '
                                         'sqrt(Kd/Ki), or Kp/Ki when Kd = 0',
                                         lo=0.0, hi=1.0e6, unit='s')

    def validate(self) -> None:
        if not self.u_clamp_min < self.u_clamp_max:
            raise ParameterError(self._prefix + 'u_clamp_min', self.u_clamp_min,
                                 f'must be < u_clamp_max ({self.u_clamp_max})')

    @property
    def tracking_time_s(self) -> float:
        """Effective back-calculation time constant (control_toolbox's default rule)."""
        if self.tracking_time_constant > 0.0:
            return self.tracking_time_constant
        if self.i <= 0.0:
            return math.inf
        if self.d > 0.0:
            return math.sqrt(self.d / self.i)
        return self.p / self.i if self.p > 0.0 else math.inf


@dataclass(frozen=True)
class PaperPidGains(Config):
    """Table 3 in the paper's units: counts per degree, per-sample sum and difference.

    ``u[k] = Kp e[k] + Ki sum_j e[j] + Kd (e[k] - e[k-1])`` with e in degrees, u in PWM.
    """

    kp: float = spec(10.0, 'Kp (Table 3)', lo=0.0, unit='counts/deg')
    ki: float = spec(0.05, 'Ki per sample (Table 3)', lo=0.0, unit='counts/(deg*sample)')
    kd: float = spec(0.05, 'Kd per sample (Table 3)', lo=0.0, unit='counts*sample/deg')

    def to_si(self, sample_period_s: float, driver: DriverParams,
              **limits: object) -> PidGains:
        """The same controller as SI gains (V/rad, V/(rad s), V s/rad) at this sample period.

        A per-sample sum ``Ki sum e`` equals ``(Ki/T) integral e dt`` and a per-sample
        difference ``Kd (e[k]-e[k-1])`` equals ``(Kd T) de/dt``. Output limits default to
        the bridge's full scale.
        """
        if not (math.isfinite(sample_period_s) and sample_period_s > 0.0):
            raise ParameterError('sample_period_s', sample_period_s, 'must be positive')
        volt_per_count = driver.supply_voltage_v / driver.pwm_max_counts
        scale = volt_per_count * DEG_PER_RAD
        kwargs: dict = {'u_clamp_max': driver.supply_voltage_v,
                        'u_clamp_min': -driver.supply_voltage_v}
        kwargs.update(limits)
        return PidGains(p=self.kp * scale, i=self.ki * scale / sample_period_s,
                        d=self.kd * scale * sample_period_s, **kwargs)


class PidTerms(NamedTuple):
    """One PID update, split into its parts (for diagnostics and analysis). A named
    tuple, not a dataclass: one is made per joint at every control sample, and a frozen
    dataclass takes twice as long to make (1.7 against 0.76 us here)."""

    p: float
    i: float
    d: float
    unsaturated: float
    output: float


class Pid:
    """Discrete PID (eq. 41): ``u = Kp e + i + Kd e_dot``, clamped, with anti-windup.

    The arithmetic is :func:`twolink_core.loop.kernel.pid_update`: the integral is stored
    already multiplied by Ki, and this sample's ``Ki e[k] dt`` is added *before* the output
    is formed (the paper's per-sample sum includes e[k]); anti-windup then corrects it.
    Non-finite inputs are refused here (the last output is held, the state kept).
    """

    def __init__(self, gains: PidGains) -> None:
        self.set_gains(gains)
        self.reset()

    @property
    def gains(self) -> PidGains:
        """Current gains (immutable)."""
        return self._gains

    def set_gains(self, gains: PidGains) -> None:
        """Swap the whole gain set. The stored integral term is kept as it is (it already
        holds Ki, so the output does not jump), only limited to the new span the integral
        may take, ``[u_min - u_max, u_max - u_min]``, as every update limits it."""
        self._gains = gains
        self._row = kernel.gain_row(gains)
        if hasattr(self, 'i_term'):
            self.i_term = kernel.clamp(self.i_term, gains.u_clamp_min - gains.u_clamp_max,
                                       gains.u_clamp_max - gains.u_clamp_min)

    def reset(self, keep_integral: bool = False) -> None:
        """Clear the state; optionally keep the integral term."""
        if not keep_integral:
            self.i_term = 0.0
        self._last_error: float | None = None
        self.last = PidTerms(0.0, self.i_term, 0.0, self.i_term, self.i_term)

    def update(self, error: float, dt_s: float, error_dot: float | None = None,
               offset: float = 0.0) -> float:
        """Compute the PID command for this sample.

        ``error_dot`` defaults to a backward difference of the error. ``offset`` is the part
        of the actuator command added outside the PID (friction compensation,
        feedforward): the limits apply to ``pid + offset``, so anti-windup sees the real
        actuator saturation; the returned value is the PID part alone.
        """
        if not (math.isfinite(error) and math.isfinite(dt_s)) or dt_s <= 0.0:
            return self.last.output          # reject: hold the last command, keep state
        if error_dot is None:
            error_dot = 0.0 if self._last_error is None else (error - self._last_error) / dt_s
        elif not math.isfinite(error_dot):
            return self.last.output
        self._last_error = error
        out, self.i_term, p, d, unsat = kernel.pid_update(self._row, self.i_term, error, dt_s,
                                                          error_dot, offset)
        self.last = PidTerms(p, self.i_term, d, unsat, out)
        return out
