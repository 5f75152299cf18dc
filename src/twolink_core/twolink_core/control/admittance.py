"""Admittance at the tip (``controller.mode: admittance``): a virtual mass-spring-damper
per base-frame axis turns the estimated tip force into an offset of the tip reference,

    M x'' + D x' + K x = F_est        (x: the offset [m], per axis x and y)

and the admitted reference (the nominal one's tip plus the offset, back through the
inverse kinematics, eq. 3-7, on the nominal reference's elbow branch) is what the usual
PID + compensator (mode ``pid_friction``) then follow. ``F_est`` is the momentum
observer's (:mod:`twolink_core.control.observer`) through ``F = J^-T tau_ext``.

The virtual system is stable and passive for M > 0, D > 0, K >= 0; K = 0 leaves the arm
where it was pushed. Two rules come from the estimate rather than from the virtual
system:

* **Standstill and stick-slip.** At standstill static friction holds whatever lies
  within +-Fs, and the friction model's value there is 0, so the estimate of a stuck
  joint carries the holding friction and moves with the controller's own command (the
  PID's integral winding, the compensator's standstill push): a "ghost" of up to 1-2 N
  at the tip with nothing touching the arm. Sliding, the estimate is good (sliding
  friction is modelled), but only once the observer has forgotten the stick: its
  velocity window must hold sliding samples only and its lag must have decayed. So,
  per joint, the virtual system takes that joint's estimate once the joint has slid
  one way for ``trust_s`` (the observer window plus three of its time constants,
  0.14 s by default); otherwise it keeps the torque it took last, as long as that is
  consistent with what a stuck joint shows (within the believed static friction
  ``band_nm`` of the estimate), and else the nearest consistent value (the edge of the
  estimate's band on the side of the torque taken before: a push on a stuck arm or a
  release, by the least it can be). A
  joint that slips for less than ``trust_s`` (the stick-slip of a set point, the
  arm's stops and starts) moves nothing. Measured against other rules (README): with
  none the virtual system went wherever the ghost pushed it; taking only what lay
  beyond Fs at standstill, it hunted between ``(F - band) / K`` and ``F / K``; taking
  every estimate while either joint moved (the rule before this one) left the
  virtual system off its rest point after most releases (the estimates of the stops
  and starts went in).
* **Delay.** The estimate is late by half the observer's velocity window plus its own
  lag ``1/K_obs`` (60 ms with the defaults); a virtual system faster than that follows
  its own echo. Refused: settings whose fastest pole ``|s|`` times that delay exceeds
  :data:`MAX_POLE_DELAY_RAD` (0.5 rad: at most 29 degrees of phase at its bandwidth).
"""
from __future__ import annotations

from dataclasses import dataclass
import math

from twolink_core.config import Config
from twolink_core.config import spec
from twolink_core.control.observer import MIN_ABS_SIN_Q2
from twolink_core.control.observer import tip_force_estimate
from twolink_core.errors import ParameterError
from twolink_core.errors import UnreachableError
from twolink_core.model.kinematics import ELBOW_DOWN
from twolink_core.model.kinematics import ELBOW_UP
from twolink_core.model.kinematics import forward
from twolink_core.model.kinematics import inverse
from twolink_core.model.kinematics import joint_rates

#: the largest ``|s| * delay`` of the virtual system's fastest pole that is accepted
MAX_POLE_DELAY_RAD = 0.5
#: ``controller.compensator.standstill_error_band_rad`` for an arm in admittance (the
#: experiment's and the measured runs' setting; the default, 0.5 deg, is the set point's):
#: the compensator's full Coulomb push at 2 counts of error. With 0.5 deg the arm stuck
#: 1-3 mm off an offset that had come back; with this it came within 1 mm in 30 of the
#: 40 runs of the README's range (benchmarks/admittance_sweep.py)
ADMITTANCE_STANDSTILL_BAND_RAD = 0.002


@dataclass(frozen=True)
class AxisAdmittance(Config):
    """The virtual mass-spring-damper along one base-frame axis."""

    mass_kg: float = spec(1.5, 'Virtual mass M', lo=0.0, lo_open=True, hi=100.0, unit='kg')
    damping_n_s_per_m: float = spec(19.0, 'Virtual damping D (default: critical, '
                                    '2 sqrt(K M))', lo=0.0, lo_open=True,
                                    hi=1e4, unit='N s/m')
    stiffness_n_per_m: float = spec(60.0, 'Virtual stiffness K (0: stays where pushed)',
                                    lo=0.0, hi=1e5, unit='N/m')

    def fastest_pole_rad_s(self) -> float:
        """``|s|`` of the faster root of ``M s^2 + D s + K``."""
        m, d, k = self.mass_kg, self.damping_n_s_per_m, self.stiffness_n_per_m
        disc = d * d - 4.0 * m * k
        if disc >= 0.0:
            return (d + math.sqrt(disc)) / (2.0 * m)
        return math.sqrt(k / m)                      # complex pair: |s| = w_n


@dataclass(frozen=True)
class AdmittanceConfig(Config):
    """``controller.admittance``: the virtual system per axis and its limits."""

    x: AxisAdmittance = spec(AxisAdmittance(), 'Along the base frame x axis')
    y: AxisAdmittance = spec(AxisAdmittance(), 'Along the base frame y axis')
    max_offset_m: float = spec(0.1, 'The offset is held within this distance of the '
                               'nominal tip reference', lo=0.0, lo_open=True, hi=1.0,
                               unit='m')
    max_force_n: float = spec(5.0, 'Estimates larger than this are taken at this size '
                              '(near a singular pose J^-T magnifies the estimate\'s '
                              'errors)', lo=0.0, lo_open=True, hi=1000.0, unit='N')
    force_threshold_n: float = spec(0.5, 'Estimates smaller than this are taken as 0 (the '
                                    'estimate\'s error on a moving arm is 0.1-0.3 N)',
                                    lo=0.0, hi=100.0, unit='N')
    singular_margin: float = spec(0.3, 'An admitted point whose elbow has |sin q2| below '
                                  'this is not taken: the offset stays where it was',
                                  lo=MIN_ABS_SIN_Q2, hi=0.99)

    def axes(self) -> tuple[AxisAdmittance, AxisAdmittance]:
        return self.x, self.y

    def check_delay(self, delay_s: float, name: str) -> None:
        """Refuse a virtual system too fast for an estimate ``delay_s`` late."""
        for label, axis in zip('xy', self.axes()):
            pole = axis.fastest_pole_rad_s()
            if pole * delay_s > MAX_POLE_DELAY_RAD:
                raise ParameterError(
                    f'{name}.{label}', axis.to_dict(),
                    f'its fastest pole, {pole:.3g} rad/s, times the force estimate\'s '
                    f'delay, {delay_s * 1e3:.0f} ms, is {pole * delay_s:.2f} rad > '
                    f'{MAX_POLE_DELAY_RAD:g}: it would follow its own late echo; lower '
                    'D/M or K/M, or a faster observer')


class Admittance:
    """The virtual system's state, stepped once per control sample, and the admitted
    reference. ``band_nm``: the believed static friction per joint (the standstill band);
    ``dead_zone_rad_s``: below this a joint counts as standing still; ``trust_s``: how
    long a joint must slide one way before its estimate is taken (0: at once)."""

    def __init__(self, config: AdmittanceConfig, links_m: tuple[float, float],
                 band_nm: tuple[float, float], dead_zone_rad_s: float,
                 trust_s: float = 0.0) -> None:
        self.config = config
        self.links_m = links_m
        self.band_nm = band_nm
        self.dead_zone_rad_s = dead_zone_rad_s
        self.trust_s = trust_s
        self.reset()

    def reset(self) -> None:
        """At rest with no offset (a restart, a mode change into admittance)."""
        self.offset_m = [0.0, 0.0]
        self.rate_m_s = [0.0, 0.0]
        self.force_n = (0.0, 0.0)            #: the force the last step took
        self.held = False                    #: the last admitted point was not taken
        self._before = None                  #: (offset, rate) before the last step
        self.admitted = None                 #: the last admitted (q, qd, qdd)
        self.taken_nm = [0.0, 0.0]           #: per joint: the torque the rule took
        self._sliding_s = [0.0, 0.0]         #: per joint: how long it has slid one way
        self._direction = [0, 0]             #: per joint: -1, 0 (standing) or 1

    def update(self, tau_nm: tuple, at_q: tuple, qd_meas: tuple, dt_s: float) -> None:
        """One control sample: the joint estimate ``tau_nm`` at the pose ``at_q`` it is
        at, through the standstill rule (per joint: taken once the joint has slid one way
        for ``trust_s``, else the torque taken before, moved into the estimate's static
        friction band when it lies outside), as a tip force (0 near a singular pose and
        below ``force_threshold_n``, at most ``max_force_n``), and the virtual system
        stepped with it."""
        for j in (0, 1):
            v = qd_meas[j]
            direction = 0 if abs(v) < self.dead_zone_rad_s else (1 if v > 0.0 else -1)
            if direction != 0 and direction == self._direction[j]:
                self._sliding_s[j] += dt_s
            else:
                self._sliding_s[j] = dt_s if direction else 0.0
            self._direction[j] = direction
            gap = tau_nm[j] - self.taken_nm[j]
            if direction != 0 and self._sliding_s[j] >= self.trust_s:
                self.taken_nm[j] = tau_nm[j]
            elif abs(gap) > self.band_nm[j]:
                self.taken_nm[j] = tau_nm[j] - math.copysign(self.band_nm[j], gap)
        f = tip_force_estimate(*at_q, *self.links_m, tuple(self.taken_nm))
        if f is None:
            f = (0.0, 0.0)
        size, limit = math.hypot(*f), self.config.max_force_n
        if size > limit:
            f = (f[0] * limit / size, f[1] * limit / size)
        elif size < self.config.force_threshold_n:
            f = (0.0, 0.0)
        self.step(f, dt_s)

    def step(self, force_n: tuple[float, float], dt_s: float) -> None:
        """One sample of ``M x'' + D x' + K x = F`` per axis (semi-implicit Euler: the rate,
        then the offset with the new rate), the offset held within ``max_offset_m``."""
        self.force_n = force_n
        self._before = (list(self.offset_m), list(self.rate_m_s))
        for i, axis in enumerate(self.config.axes()):
            accel = (force_n[i] - axis.damping_n_s_per_m * self.rate_m_s[i]
                     - axis.stiffness_n_per_m * self.offset_m[i]) / axis.mass_kg
            self.rate_m_s[i] += accel * dt_s
            self.offset_m[i] += self.rate_m_s[i] * dt_s
        norm = math.hypot(*self.offset_m)
        limit = self.config.max_offset_m
        if norm > limit:
            self.offset_m = [v * limit / norm for v in self.offset_m]
            self.rate_m_s = [0.0, 0.0]

    def reference(self, q_d: tuple, qd_d: tuple, qdd_d: tuple) -> tuple[tuple, tuple, tuple]:
        """The admitted reference: the nominal one's tip plus the offset, through the
        inverse kinematics on the nominal reference's elbow branch, its velocity the
        nominal tip velocity plus the offset's rate. Where that point is out of reach or
        within ``singular_margin`` of a singular pose, the offset of the sample before,
        at rest (``held`` says so); the nominal reference if even that is not."""
        admitted = self._admitted(q_d, qd_d, qdd_d)
        if admitted is None and self._before is not None:
            self.offset_m, self.rate_m_s = self._before[0], [0.0, 0.0]
            admitted = self._admitted(q_d, qd_d, qdd_d)
            self.held = True
        else:
            self.held = admitted is None
        self.admitted = admitted if admitted is not None else (q_d, qd_d, qdd_d)
        return self.admitted

    def _admitted(self, q_d: tuple, qd_d: tuple, qdd_d: tuple):
        l1, l2 = self.links_m
        x, y = forward(q_d[0], q_d[1], l1, l2)
        s1, c1 = math.sin(q_d[0]), math.cos(q_d[0])
        s12, c12 = math.sin(q_d[0] + q_d[1]), math.cos(q_d[0] + q_d[1])
        xd = (-l1 * s1 - l2 * s12) * qd_d[0] - l2 * s12 * qd_d[1]
        yd = (l1 * c1 + l2 * c12) * qd_d[0] + l2 * c12 * qd_d[1]
        elbow = ELBOW_DOWN if math.sin(q_d[1]) > 0.0 else ELBOW_UP
        try:
            q1, q2 = inverse(float(x) + self.offset_m[0], float(y) + self.offset_m[1],
                             l1, l2, elbow)
        except UnreachableError:
            return None
        if abs(math.sin(q2)) < self.config.singular_margin or \
                math.sin(q2) * math.sin(q_d[1]) < 0.0:
            return None
        q1 = q_d[0] + math.remainder(q1 - q_d[0], 2.0 * math.pi)     # near the nominal
        qd, qdd = joint_rates(q1, q2, xd + self.rate_m_s[0], yd + self.rate_m_s[1], 0.0, 0.0,
                              l1, l2)
        return (q1, q2), qd, qdd_d


@dataclass(frozen=True)
class PushResponse:
    """How an arm in admittance answered one push held from ``start_s`` to ``end_s``
    (the issue's measures): the estimate ``estimate_after_s`` after the step and its
    error, the tip's mean offset over the push's last ``hold_s`` against ``F / K`` and
    its peak to peak over the last half of that (a limit cycle shows there), and the
    largest offset from ``return_after_s`` after the release to the end."""

    force_n: tuple[float, float]
    expected_offset_m: tuple[float, float]
    estimate_n: tuple[float, float]
    estimate_error_percent: float
    steady_offset_m: tuple[float, float]
    steady_error_percent: float
    steady_peak_to_peak_m: float
    returned_within_m: float

    def to_dict(self) -> dict:
        return {name: (list(value) if isinstance(value, tuple) else value)
                for name, value in self.__dict__.items()}


def push_response(time_s, offset_m, estimate_n, force_n: tuple[float, float],
                  stiffness_n_per_m: tuple[float, float], start_s: float, end_s: float,
                  estimate_after_s: float = 0.1, hold_s: float = 1.0,
                  return_after_s: float = 2.0) -> PushResponse:
    """:class:`PushResponse` from per-sample arrays: ``time_s`` (n), the tip's offset
    from its nominal point ``offset_m`` (n x 2), the tip force estimate at the sample it
    is at ``estimate_n`` (n x 2, NaN where there is none)."""
    import numpy as np
    time_s, offset_m = np.asarray(time_s), np.asarray(offset_m)
    estimate_n = np.asarray(estimate_n)
    size = math.hypot(*force_n)
    expected = tuple(f / k if k > 0.0 else math.nan
                     for f, k in zip(force_n, stiffness_n_per_m))
    k = int(np.searchsorted(time_s, start_s + estimate_after_s))
    estimate = tuple(float(v) for v in estimate_n[min(k, len(time_s) - 1)])
    held = offset_m[(time_s >= end_s - hold_s) & (time_s < end_s)]
    back = offset_m[time_s >= end_s + return_after_s]
    steady = tuple(float(v) for v in held.mean(axis=0))
    return PushResponse(
        force_n=tuple(force_n), expected_offset_m=expected, estimate_n=estimate,
        estimate_error_percent=100.0 * math.hypot(estimate[0] - force_n[0],
                                                  estimate[1] - force_n[1]) / size,
        steady_offset_m=steady,
        steady_error_percent=100.0 * math.hypot(steady[0] - expected[0],
                                                steady[1] - expected[1])
        / math.hypot(*expected),
        steady_peak_to_peak_m=float(np.ptp(held[len(held) // 2:], axis=0).max()),
        returned_within_m=float(np.hypot(*back.T).max()) if len(back) else math.nan)


def simulated_push_response(scenario, result) -> PushResponse:
    """:class:`PushResponse` of an offline run (``twolink_core.sim.simulation.simulate``)
    of ``scenario`` with its scripted push (``plant.push_*``): the tip against its
    nominal point, the estimate of each sample at the pose it is at (half the observer's
    window earlier, where the velocity it used is centred)."""
    import numpy as np
    arm = scenario.robot.arm
    links = (arm.link1_length_m, arm.link2_length_m)

    def tip(q):
        return np.stack(forward(q[:, 0], q[:, 1], *links), axis=1)

    nominal = tip(result.reference_position)
    delay = round(0.5 * scenario.controller.observer_window_s
                  * scenario.timing.control_rate_hz)
    estimate = np.full_like(nominal, np.nan)
    for k in range(delay, len(result.time)):
        f = tip_force_estimate(*result.encoder_position[k - delay], *links,
                               result.parts['external_torque'][k])
        if f is not None:
            estimate[k - delay] = f
    cfg, plant = scenario.controller.admittance, scenario.plant
    start = plant.push_start_s
    return push_response(result.time, tip(result.position) - nominal, estimate,
                         tuple(plant.push_force_n),
                         (cfg.x.stiffness_n_per_m, cfg.y.stiffness_n_per_m), start,
                         start + plant.push_duration_s)
