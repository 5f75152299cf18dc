"""Friction and gravity identification with gravity on, both joints (no ROS): the program
that moves the arm and what it records; the fits are :mod:`twolink_core.ident.fit`'s.

A **program** (:class:`IdentificationProgram`) stands in for the controller: at every
control sample it takes the encoder angles and answers a PWM per joint, the joint under
test moving while the other is held by a PID. It is a pure function of the samples it
is fed, so the same program gives the same record offline (:func:`run_offline`, the
lockstep schedule of :mod:`twolink_core.sim.simulation`) and through the node graph (the
runner feeds it the bridge's encoder samples). What it does:

* **probes**, per joint, at ``poses`` poses about the hanging pose, outward from it, one
  side and then the other (the other joint hanging, held without an integral so that it
  stands still): hold (the PID takes the joint to within ``arrive_rad`` of the pose and
  lets it go, held by its gravity feedforward), then an open-loop voltage ramp up until
  the encoder moves ``breakaway_counts``, hold again, the same ramp down. Up, the motor
  torque at breakaway is ``G + Fs+``; down, ``G - Fs-``. Each ramp is placed on the
  breakaway the program predicts from the nominal gravity and the probes done so far (it
  learns the nominal model's gravity error): fast up to a slow band about it, whose width
  follows how well the joint's breakaways were predicted; one that breaks away before its
  band is repeated with the whole band.
* **constant-velocity runs** at ``speeds`` log-spaced speeds per direction and joint: a
  PID tracks a ramp at that speed (gravity feedforward from the nominal model; the angle
  and velocity between counts, :class:`~twolink_core.model.encoder.CountInterpolator`),
  and the friction is the torque balance over a smooth window
  (:func:`~twolink_core.ident.fit.window_balance`: motor torque minus the identified
  gravity, the inertia and the Coriolis torque, from encoder angles only). The window is
  centred on the hanging pose and is long enough for the encoder to resolve the speed
  (``window_counts`` counts). With ``runs_together`` both joints run at once where both
  speeds lie below or both above a band about the nominal Stribeck velocity
  (``solo_band_vs``); inside it, where the runs resolve vs, one joint at a time. Below
  the Stribeck velocity sliding is unstable under any controller this encoder allows
  (the friction's negative slope outruns the damping): the joint sticks and slips. Such
  runs are recognised by their irregular count intervals, or by lying below the fit's
  range (:func:`~twolink_core.ident.fit.fit_stribeck_runs`), reported, and left out of
  the fit.

:func:`~twolink_core.ident.fit.analyze` turns a record into the eight eq. (42) parameters
per joint (Fs and the gravity parameters ``g (m1 lg1 + m2 l1)`` and ``g m2 lg2`` of eq.
23-24 from one fit over every probe, :func:`~twolink_core.ident.fit.fit_breakaway`; Fc,
Fv and vs by a least-squares fit of the runs with Fs fixed). Units: SI and radians
throughout; PWM counts only at the program's output.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass
from dataclasses import field
import math

import numpy as np
from numpy.typing import NDArray

from twolink_core.config import Config
from twolink_core.config import spec
from twolink_core.control.pid import Pid
from twolink_core.control.pid import PidGains
from twolink_core.errors import ParameterError
from twolink_core.loop import kernel
from twolink_core.model.dynamics import ArmModel
from twolink_core.model.dynamics import gravity
from twolink_core.model.dynamics import gravity_at
from twolink_core.model.dynamics import plant_row
from twolink_core.model.encoder import CountInterpolator
from twolink_core.model.params import RobotParams

HANGING = (-math.pi / 2.0, 0.0)
#: a segment that ended this long [s] before a device fault was reported is voided with
#: the one in progress: the report comes some milliseconds after the fault
FAULT_VOID_S = 0.2
#: probes of the hanging pose per direction (their median is Fs)
HANGING_REPEATS = 3
#: a run goes on this long after its window closes
RUN_TAIL_S = 0.05
#: the gravity error is learnt only once the probes' gravity shapes spread this far
MIN_SHAPE_SPREAD = 0.05
#: a probe's motion counts from its second count: a joint resting on a count's edge can
#: flicker one count as its ramp starts (a jolt from the other joint), which is no
#: breakaway
PROBE_FIRST_COUNT = 2


@dataclass(frozen=True)
class IdentificationPlan(Config):
    """What the identification program does (defaults: about 2.5 minutes of motion)."""

    speeds: int = spec(12, 'Constant-velocity runs per direction and joint', lo=12, hi=40)
    min_speed_rad_s: float = spec(0.01, 'Slowest run (below the Stribeck velocity; the fit '
                                  'uses the runs above 1.3 x vs)',
                                  lo=1e-4, hi=1.0, unit='rad/s')
    max_speed_rad_s: tuple = spec((0.8, 1.5), 'Fastest run per joint', unit='rad/s')
    half_range_rad: tuple = spec((0.5, 0.8), 'Runs and probes stay within this of the '
                                 'hanging pose, per joint', unit='rad')
    window_counts: int = spec(40, 'A run\'s window covers at least this many encoder counts',
                              lo=10, hi=100000)
    min_window_s: float = spec(0.5, 'Shortest window of a run', lo=0.05, hi=10.0, unit='s')
    max_window_s: float = spec(12.0, 'Longest window of a run', lo=0.5, hi=120.0, unit='s')
    lead_s: float = spec(0.5, 'Time at speed before a run\'s window opens', lo=0.1, hi=10.0,
                         unit='s')
    settle_s: float = spec(0.5, 'Hold before each probe and run', lo=0.1, hi=10.0, unit='s')
    poses: int = spec(9, 'Gravity probe poses per joint (odd: the hanging pose in the '
                      'middle)', lo=5, hi=41)
    ramp_rate_v_s: float = spec(1.0, 'Breakaway ramp rate of a joint\'s first probe per '
                                'side (no breakaway seen yet)', lo=0.01, hi=50.0, unit='V/s')
    approach_rate_v_s: float = spec(4.0, 'Ramp rate up to the slow band once a breakaway '
                                    'was seen (the joint is stuck there)', lo=0.01, hi=50.0,
                                    unit='V/s')
    slow_ramp_rate_v_s: float = spec(0.2, 'Breakaway ramp rate within slow_ramp_band_v of '
                                     'the breakaway seen before (so that the duty level in '
                                     'force at breakaway is known)', lo=0.001, hi=50.0,
                                     unit='V/s')
    slow_ramp_band_v: float = spec(0.3, 'See slow_ramp_rate_v_s: the band of a joint\'s '
                                   'first probes, and of a probe repeated because it broke '
                                   'away before its band', lo=0.0, hi=12.0, unit='V')
    band_spreads: float = spec(4.0, 'Once a joint\'s breakaways were predicted a few times, '
                               'its slow band is this many times their spread (a robust '
                               'standard deviation), within min_band_v and '
                               'slow_ramp_band_v; 0: always slow_ramp_band_v', lo=0.0,
                               hi=100.0)
    min_band_v: float = spec(0.1, 'Narrowest slow band (about two duty steps)', lo=0.0,
                             hi=12.0, unit='V')
    ramp_limit_v: float = spec(11.5, 'A ramp that reaches this voltage without moving: '
                               'the joint never broke away', lo=0.5, hi=12.0, unit='V')
    breakaway_counts: int = spec(4, 'Counts moved that end a breakaway ramp', lo=3, hi=50)
    hold_kp: tuple = spec((300.0, 300.0), 'Program PID per joint: proportional gain',
                          unit='V/rad')
    hold_ki: tuple = spec((300.0, 300.0), 'Program PID per joint: integral gain',
                          unit='V/(rad*s)')
    hold_kd: tuple = spec((20.0, 5.0), 'Program PID per joint: derivative gain (on the '
                          'measured velocity)', unit='V*s/rad')
    still_s: float = spec(0.2, 'A ramp starts only after both joints stood still this '
                          'long', lo=0.0, hi=5.0, unit='s')
    arrive_rad: float = spec(0.03, 'A probed joint within this of its pose is let go: '
                             'held by its gravity feedforward and static friction, as its '
                             'ramp starts (the probe records where it stood)', lo=0.0,
                             hi=0.2, unit='rad')
    joints: tuple = spec((1, 2), 'Joints to identify (1, 2)')
    runs_together: bool = spec(True, 'Both joints\' constant-velocity runs at once (each '
                               'pair shares its lead and window; the balance takes off '
                               'their coupling: gravity, Coriolis, inertia); false: one '
                               'joint at a time')
    solo_band_vs: tuple = spec((0.8, 5.0), 'Runs together: a speed index where either joint\'s '
                               'speed lies between these multiples of its nominal Stribeck '
                               'velocity runs one joint at a time (those runs resolve vs, '
                               'and a partner\'s slips or transients disturb them); the '
                               'slower and the faster ones run in pairs')

    def validate(self) -> None:
        for name in ('max_speed_rad_s', 'half_range_rad', 'hold_kp', 'hold_ki', 'hold_kd'):
            value = getattr(self, name)
            if len(value) != 2 or not all(isinstance(v, (int, float)) and v > 0
                                          for v in value):
                raise ParameterError(self._prefix + name, list(value),
                                     'needs two positive numbers (joint 1, joint 2)')
        for j in (0, 1):
            if self.max_speed_rad_s[j] <= self.min_speed_rad_s:
                raise ParameterError(self._prefix + 'max_speed_rad_s', self.max_speed_rad_s[j],
                                     f'must exceed min_speed_rad_s {self.min_speed_rad_s}')
        band = self.solo_band_vs
        if len(band) != 2 or not all(isinstance(v, (int, float)) and v >= 0 for v in band) \
                or band[0] > band[1]:
            raise ParameterError(self._prefix + 'solo_band_vs', list(band),
                                 'needs two multiples of vs, low <= high')
        if self.poses % 2 == 0:
            raise ParameterError(self._prefix + 'poses', self.poses,
                                 'must be odd: the hanging pose is the middle one')
        if not self.joints or any(j not in (1, 2) for j in self.joints):
            raise ParameterError(self._prefix + 'joints', list(self.joints),
                                 'must name joints 1 and/or 2')

    def speed_list(self, joint: int) -> NDArray:
        """The run speeds of joint index ``joint`` (log-spaced, ascending) [rad/s]."""
        return np.geomspace(self.min_speed_rad_s, self.max_speed_rad_s[joint], self.speeds)

    def pose_list(self, joint: int) -> NDArray:
        """Probe angles of joint index ``joint`` relative to the hanging pose [rad]."""
        r = self.half_range_rad[joint]
        return np.linspace(-r, r, self.poses)

    def lead_and_window_s(self, joint: int, speed: float, rad_per_count: float
                          ) -> tuple[float, float]:
        """A run's lead (time at speed before its window) and window: enough counts,
        within the travel the range leaves (at most 40 % of it is lead)."""
        travel_s = 2.0 * self.half_range_rad[joint] / speed
        lead = min(self.lead_s, 0.4 * travel_s / 2.0)
        want = max(self.min_window_s, self.window_counts * rad_per_count / speed)
        return lead, min(want, self.max_window_s, travel_s - 2.0 * lead)

    def pair_lead_and_window_s(self, speeds: tuple, rad_per_count: float
                               ) -> tuple[float, float]:
        """The lead and window both joints share in a run together at ``speeds`` (joint
        1, joint 2): the shorter lead and the longer window the two want, within the
        travel each joint's range leaves."""
        solo = [self.lead_and_window_s(j, speeds[j], rad_per_count) for j in (0, 1)]
        lead = min(s[0] for s in solo)
        caps = [2.0 * self.half_range_rad[j] / speeds[j] - 2.0 * lead for j in (0, 1)]
        return lead, min(max(s[1] for s in solo), *caps)


@dataclass
class Segment:
    """One step of the program (what the analysis needs to find it in the record)."""

    kind: str                      #: 'hold', 'ramp' (breakaway probe) or 'run'
    joint: int                     #: joint index under test
    target: tuple                  #: angles held (hold, ramp) or the run's start
    direction: float = 0.0         #: +1 / -1 (ramp, run)
    speed_rad_s: float = 0.0       #: run speed
    duration_s: float = 0.0        #: hold: its length; run: lead + window + tail
    window_s: float = 0.0          #: run: the averaging window (after the lead)
    pose_rad: float = 0.0          #: probe pose relative to hanging
    t_start: float = math.nan      #: filled by the program
    t_end: float = math.nan
    start_counts: int = 0          #: ramp: the count it started from
    ramp_v0: float = 0.0           #: ramp: the voltage it started from
    slow_from_v: float = math.nan  #: ramp: the voltage from which it goes slowly
    ramp_ff_v: float = 0.0         #: ramp: the nominal gravity feedforward at its start
    ramp_shape: list = field(default_factory=list)  #: ramp: gravity's shape at its start
    broke: bool = False            #: ramp: it moved before the limit
    band_v: float = math.nan       #: ramp: its slow band (NaN: no breakaway seen before)
    t_slow: float = math.nan       #: ramp: when its slow part began (the start if all slow)
    t_moved: float = math.nan      #: ramp: when it had moved PROBE_FIRST_COUNT counts
    superseded: bool = False       #: ramp: it broke before its slow band and was repeated
    repeat: bool = False           #: ramp: the repeat of one that broke before its band
    #: run: the other joint's run at the same time (same start, lead, window and end),
    #: which the program drives alongside; it is not in the program's list itself
    companion: Segment | None = None

    def with_companions(self) -> list[Segment]:
        """This segment and its companion run, if any."""
        return [self] if self.companion is None else [self, self.companion]

    def to_dict(self) -> dict:
        """The segment's fields for a JSON file (its companion's nested)."""
        out = {k: v for k, v in vars(self).items() if k != 'companion'}
        out['companion'] = None if self.companion is None else self.companion.to_dict()
        return out


def check_reachable(plan: IdentificationPlan, robot: RobotParams) -> None:
    """Refuse a plan the nominal arm cannot do: a top speed whose voltage (its friction,
    back-EMF and the largest gravity torque on its path, with a 20 % margin) exceeds the
    supply. ParameterError names the joint and the numbers."""
    from twolink_core.model.friction import stribeck_scalar
    model = ArmModel.from_params(robot.arm, robot.motor)
    kt, ke = robot.motor.torque_per_volt, robot.motor.back_emf_v_s_rad
    for jn in plan.joints:
        j = jn - 1
        speed = plan.max_speed_rad_s[j]
        q = np.array([list(HANGING)] * 2)
        q[:, j] += [-plan.half_range_rad[j], plan.half_range_rad[j]]
        g = float(np.abs(gravity(model, q)[:, j]).max())
        need = 1.2 * ((stribeck_scalar(speed, robot.friction.joint(j)) + g) / kt + ke * speed)
        if need > robot.driver.supply_voltage_v:
            raise ParameterError(f'max_speed_rad_s (joint {jn})', speed,
                                 f'needs about {need:.1f} V with the largest gravity torque '
                                 f'on a +-{plan.half_range_rad[j]:g} rad path; the supply is '
                                 f'{robot.driver.supply_voltage_v:g} V: unreachable')


def build_segments(plan: IdentificationPlan, rad_per_count: float,
                   vs_rad_s: tuple = (0.0, 0.0)) -> list[Segment]:
    """The program as a list of segments: per joint, the probes, then its runs; or, with
    ``runs_together`` and both joints, every probe first and then the runs of both."""
    out: list[Segment] = []
    together = plan.runs_together and len(plan.joints) == 2
    band = tuple(tuple(k * vs_rad_s[j] for k in plan.solo_band_vs) for j in (0, 1))
    for jn in plan.joints:
        j = jn - 1
        # outward from the hanging pose, one side and then the other: each probe's
        # breakaway is predicted from the ones nearer the hanging pose (see
        # IdentificationProgram), and the joint moves a pose step between probes but once
        # (alternating sides moved it three times as far, 7.2 rad against 2.4 at 9 poses)
        order = sorted(plan.pose_list(j), key=lambda p: (p > 1e-12, round(abs(p), 12)))
        for pose in order:
            target = list(HANGING)
            target[j] += float(pose)
            reps = HANGING_REPEATS if abs(pose) < 1e-12 else 1
            for _ in range(reps):
                for direction in (1.0, -1.0):
                    out.append(Segment('hold', j, tuple(target), duration_s=plan.settle_s,
                                       pose_rad=float(pose)))
                    out.append(Segment('ramp', j, tuple(target), direction=direction,
                                       pose_rad=float(pose)))
        if not together:
            out += _runs_of(plan, (j,), rad_per_count, band)
    if together:
        out += _runs_of(plan, (0, 1), rad_per_count, band)
    out.append(Segment('hold', 0, HANGING, duration_s=plan.settle_s))
    return out


def _runs_of(plan: IdentificationPlan, joints: tuple, rad_per_count: float,
             solo_band_rad_s: tuple) -> list[Segment]:
    """The hold and run segments of the constant-velocity runs of ``joints`` (indices), by
    speed index: one joint's; or both joints', the i-th speed of each in one run where
    both lie below or both above their ``solo_band_rad_s`` (per joint: low, high), else
    one joint after the other."""
    out: list[Segment] = []
    speed_lists = [plan.speed_list(j) for j in joints]
    for index in range(plan.speeds):
        speeds = tuple(float(lst[index]) for lst in speed_lists)
        side = [-1 if v < band[0] else 1 if v > band[1] else 0
                for v, band in zip(speeds, (solo_band_rad_s[j] for j in joints))]
        if len(joints) == 2 and (side[0] == 0 or side[0] != side[1]):
            out += _runs_at(plan, (0,), speeds[:1], rad_per_count)
            out += _runs_at(plan, (1,), speeds[1:], rad_per_count)
        else:
            out += _runs_at(plan, joints, speeds, rad_per_count)
    return out


def _runs_at(plan: IdentificationPlan, joints: tuple, speeds: tuple, rad_per_count: float
             ) -> list[Segment]:
    """A hold and a run each way for ``joints`` at ``speeds``: one joint, or both together
    (joint 2 against joint 1, so that link 2's absolute angle sweeps less; one lead and
    window, both windows centred on the hanging pose at the same time)."""
    if len(joints) == 2:
        lead, window = plan.pair_lead_and_window_s(speeds, rad_per_count)
    else:
        lead, window = plan.lead_and_window_s(joints[0], speeds[0], rad_per_count)
    out: list[Segment] = []
    for direction in (1.0, -1.0):
        directions = (direction, -direction)[:len(joints)]
        start = list(HANGING)
        for j, v, d in zip(joints, speeds, directions):
            start[j] -= d * v * (lead + window / 2.0)
        runs = [Segment('run', j, tuple(start), direction=d, speed_rad_s=v,
                        window_s=window, duration_s=lead + window + RUN_TAIL_S)
                for j, v, d in zip(joints, speeds, directions)]
        if len(runs) == 2:
            runs[0].companion = runs[1]
        out.append(Segment('hold', joints[0], tuple(start), duration_s=plan.settle_s))
        out.append(runs[0])
    return out


class IdentificationProgram:
    """The identification as a controller: ``command(t, q, qd)`` -> PWM per joint.

    Holds and runs are PIDs on position (gravity feedforward from the nominal model, the
    run's back-EMF voltage as feedforward); a ramp is open loop on the joint under test.
    Switching between them is bumpless: the PID's integral takes the voltage in force.
    """

    def __init__(self, plan: IdentificationPlan, robot: RobotParams,
                 control_period_s: float) -> None:
        self.plan = plan
        self.robot = robot
        self.dt = control_period_s
        check_reachable(plan, robot)
        self.model = ArmModel.from_params(robot.arm, robot.motor)
        self.rad_per_count = robot.encoder.rad_per_count
        self.v_per_count = robot.driver.supply_voltage_v / robot.driver.pwm_max_counts
        self.vmax = robot.driver.supply_voltage_v
        self._per_volt = robot.motor.torque_per_volt      # a property: once, not per sample
        # the band of speeds run alone, from the nominal model's Stribeck velocities
        vs_nominal = tuple(max(robot.friction.joint(j).vs_pos, robot.friction.joint(j).vs_neg)
                           for j in (0, 1))
        self.segments = build_segments(plan, self.rad_per_count, vs_nominal)
        self.index = 0
        self.pids = [Pid(PidGains(p=plan.hold_kp[j], i=plan.hold_ki[j], d=plan.hold_kd[j],
                                  u_clamp_max=self.vmax, u_clamp_min=-self.vmax))
                     for j in range(2)]
        #: per joint, when its count changed: whether it stands still, and its angle and
        #: velocity between counts for the runs' PID
        self._timing = [CountInterpolator(self.rad_per_count) for _ in range(2)]
        #: the probed joint reached its pose in the current hold and was let go (True),
        #: not yet (False), or slid off and is held by the PID for the rest of it (None);
        #: see _arrival
        self._arrived: bool | None = False
        self._let_go_correction_v = 0.0
        #: breakaway voltage beyond the gravity feedforward seen first, per joint and side
        self._breakaway_v: dict[tuple[int, float], float] = {}
        #: per joint, how far each breakaway lay from the prediction its band was placed
        #: on [V] (positive: later), for the width of the next bands (see _band_v)
        self._prediction_errors: list[list[float]] = [[], []]
        #: per joint, the finished probes' gravity shape at their pose, direction and how
        #: far their breakaway lay from the nominal prediction [V] (see _gravity_correction)
        self._gravity_log: list[list[tuple[list, float, float]]] = [[], []]
        self.volts = [0.0, 0.0]
        #: why the program stopped early (a joint that never broke away), or None
        self.failure: str | None = None
        #: (segment, the program's state just before it began), for :meth:`interrupt`
        self._snapshots: list[tuple[Segment, dict]] = []
        #: the graph times of the device faults the program went back over
        self.interruptions: list[float] = []

    #: what :meth:`interrupt` puts back: everything the samples change
    _STATE = ('segments', 'index', 'pids', '_arrived', '_let_go_correction_v',
              '_breakaway_v', '_prediction_errors', '_gravity_log', 'volts', 'failure')

    def stop(self, reason: str) -> None:
        """End the program now (:attr:`failure` says why); it then holds the hanging pose."""
        self.failure = reason

    def interrupt(self, t: float) -> None:
        """The device stopped driving the arm (its watchdog tripped on a stalled host and
        it was armed again), reported at graph time ``t``: the segment in progress, and
        any that ended within :data:`FAULT_VOID_S` before ``t``, are void. The program
        goes back to the state it had before the first of them began (what it learnt
        from them forgotten, a failure they caused undone), holds that segment's start
        pose again and runs them afresh; the analysis then sees only the new ones."""
        void_from = t - FAULT_VOID_S
        chosen = None
        for seg, state in reversed(self._snapshots):
            if math.isnan(seg.t_end) or seg.t_end >= void_from:
                chosen = state
            else:
                break
        self.interruptions.append(t)
        if chosen is None:
            return                     # nothing had begun since: nothing is lost
        for name, value in copy.deepcopy(chosen).items():
            setattr(self, name, value)
        self._snapshots = []
        seg = self.segments[self.index]
        if seg.kind != 'hold':         # back to its start pose first, from 0 V
            self.segments.insert(self.index, Segment('hold', seg.joint, seg.target,
                                                     duration_s=self.plan.settle_s,
                                                     pose_rad=seg.pose_rad))
        for pid in self.pids:
            pid.reset()
        self.volts = [0.0, 0.0]
        self._timing = [CountInterpolator(self.rad_per_count) for _ in range(2)]

    @property
    def done(self) -> bool:
        """Whether every segment has run, or the program gave up (:attr:`failure`); it
        then holds the hanging pose."""
        return self.index >= len(self.segments) or self.failure is not None

    def total_s(self) -> float:
        """An upper bound of the program's length (ramps at their limit)."""
        plan = self.plan
        ramp = (2.0 * plan.ramp_limit_v / min(plan.ramp_rate_v_s, plan.approach_rate_v_s)
                + 2.0 * plan.slow_ramp_band_v / plan.slow_ramp_rate_v_s)
        return sum(s.duration_s if s.kind != 'ramp' else ramp for s in self.segments)

    @staticmethod
    def _gravity_shape(j: int, q: tuple) -> list[float]:
        """Gravity's shape at joint ``j`` for the probes' poses, eq. (23)-(24): joint 2's
        ``cos(q1 + q2)``; joint 1's ``cos q1``, link 2 hanging (its two columns are then
        one, and fitting both would fit noise)."""
        return [math.cos(q[0])] if j == 0 else [math.cos(q[0] + q[1])]

    def _gravity_correction(self, j: int, direction: float, q: tuple) -> float:
        """How far from the nominal prediction (gravity feedforward plus the first
        breakaway seen) the next breakaway at ``q`` will be [V], from the probes done so
        far: least squares of ``c . shape(q) + b_direction`` (the nominal model's gravity
        error, and each side's offset from its first probe), refitted without the probes
        more than 3 x the median residual off; 0 before any. ``direction`` 0: the
        gravity error alone."""
        log = self._gravity_log[j]
        if not log:
            return 0.0
        rows = np.array([list(shape) + [1.0 if d > 0 else 0.0, 1.0 if d < 0 else 0.0]
                         for shape, d, _ in log])
        errs = np.array([err for _, _, err in log])
        if float(np.ptp(rows[:, 0])) < MIN_SHAPE_SPREAD:
            # every probe so far at one pose (the hanging one's repeats): gravity's shape
            # does not vary there, and a fit of it extrapolated a count's rounding into
            # volts (seen: a ramp 3.7 V past its band, 18.7 s long)
            rows[:, 0] = 0.0
        keep = np.ones(len(errs), dtype=bool)
        for _ in range(2):
            coef, *_ = np.linalg.lstsq(rows[keep], errs[keep], rcond=None)
            residual = np.abs(errs - rows @ coef)
            if keep.sum() < 5:
                break
            keep = residual <= 3.0 * max(float(np.median(residual[keep])), 1e-3)
        x = list(self._gravity_shape(j, q)) + [1.0 if direction > 0 else 0.0,
                                                1.0 if direction < 0 else 0.0]
        return float(np.dot(x, coef))

    def _feedforward(self, q: tuple) -> list[float]:
        """Gravity feedforward [V] at ``q``: :func:`~twolink_core.model.dynamics.gravity`
        (eq. 23-24) for one pose, without its array handling (called at every control
        sample)."""
        g1, g2 = gravity_at(self.model, float(q[0]), float(q[1]))
        return [float(g1) / self._per_volt, float(g2) / self._per_volt]

    def _band_v(self, seg: Segment) -> float:
        """The slow band of ramp ``seg`` [V]: ``band_spreads`` times the spread of the
        joint's breakaways about their predictions so far (1.4826 x their median absolute
        value: a robust standard deviation, an outlier of a probe that broke late
        counting little), within ``min_band_v`` and ``slow_ramp_band_v``; the whole
        ``slow_ramp_band_v`` for a joint's first probes (fewer than four predicted) and
        for a repeat. Most of a probe's time is its slow part, so a band fitted to how
        well the program predicts saves most of it (seen: predictions within 0.03 V,
        against the 0.3 V band)."""
        plan = self.plan
        errors = self._prediction_errors[seg.joint]
        if seg.repeat or plan.band_spreads == 0.0 or len(errors) < 4:
            return plan.slow_ramp_band_v
        spread = 1.4826 * float(np.median(np.abs(errors)))
        return min(plan.slow_ramp_band_v, max(plan.min_band_v, plan.band_spreads * spread))

    def _after_ramp(self, seg: Segment) -> None:
        """Learn from a finished ramp: its prediction error, and a repeat (hold and
        ramp, the whole band) if it broke away before its band, where the ramp is fast and
        the duty level at the breakaway is not known well."""
        if not seg.broke or math.isnan(seg.slow_from_v):
            return
        v_break = self._ramp_voltage(seg, seg.t_moved)
        centre = seg.slow_from_v + seg.direction * seg.band_v
        self._prediction_errors[seg.joint].append(seg.direction * (v_break - centre))
        if seg.t_moved < seg.t_slow and not seg.repeat:
            seg.superseded = True
            again = [Segment('hold', seg.joint, seg.target, duration_s=self.plan.settle_s,
                             pose_rad=seg.pose_rad),
                     Segment('ramp', seg.joint, seg.target, direction=seg.direction,
                             pose_rad=seg.pose_rad, repeat=True)]
            self.segments[self.index:self.index] = again

    def _pid(self, j: int, ref: float, vref: float, q: tuple, qd: tuple,
             offset: float, dt: float) -> float:
        u = self.pids[j].update(ref - q[j], dt, error_dot=vref - qd[j], offset=offset)
        return kernel.clamp(u + offset, -self.vmax, self.vmax)

    def _probed_joint(self) -> int | None:
        """The joint whose breakaway probe the current segment is part of (its ramp, or
        the hold before it), or None."""
        for seg in self.segments[self.index:self.index + 2]:
            if seg.kind == 'ramp':
                return seg.joint
            if seg.kind != 'hold':
                return None
        return None

    def _begin(self, seg: Segment, t: float, q: tuple) -> None:
        for part in seg.with_companions():
            part.t_start = t
        self._arrived = False
        probed = self._probed_joint()
        if probed is not None and self.pids[1 - probed].i_term != 0.0:
            # while a joint is probed the other is held without an integral: one that
            # wound up against static friction holds it at the edge of slipping (the hold
            # hunts by a count), and a jolt of the probed joint then slips it, which moves
            # the probed joint's breakaway (seen: joint 2's up probes at negative poses
            # 15-21 mN m early, joint 1 slipping 10 ms before them) and keeps the hold
            # before the next probe from ever standing still
            self.pids[1 - probed].reset()
        if seg.kind == 'ramp':
            # start unloaded: a hold can leave the joint pressed against its static friction
            # on one side (the PID's integral stops wherever the joint sticks), so the ramp
            # starts from the gravity feedforward (friction carrying nothing), or a quarter
            # of the breakaway seen before on the other side of it
            seg.start_counts = int(math.floor(q[seg.joint] / self.rad_per_count))
            seg.ramp_ff_v = self._feedforward(q)[seg.joint]
            seg.ramp_shape = self._gravity_shape(seg.joint, q)
            ff = seg.ramp_ff_v + self._gravity_correction(seg.joint, seg.direction, q)
            seen = self._breakaway_v.get((seg.joint, seg.direction))
            seg.ramp_v0 = ff if seen is None else ff - 0.25 * seen
            seg.t_slow = t
            if seen is not None:
                seg.band_v = self._band_v(seg)
                seg.slow_from_v = ff + seen - seg.direction * seg.band_v
                gap = max(0.0, seg.direction * (seg.slow_from_v - seg.ramp_v0))
                seg.t_slow = t + gap / self.plan.approach_rate_v_s

    def _hold_from(self, j: int, offset: float) -> None:
        """Bumpless hand-over to the PID: its integral takes the voltage in force."""
        self.pids[j].reset()
        self.pids[j].i_term = self.volts[j] - offset

    def command(self, t: float, q: tuple, qd: tuple) -> tuple[float, float]:
        """PWM counts for both joints at control sample ``t`` [s] with encoder angles ``q``
        and velocities ``qd``."""
        for j in (0, 1):
            self._timing[j].update(t, q[j])
        while not self.done:
            seg = self.segments[self.index]
            if math.isnan(seg.t_start):
                self._snapshots = self._snapshots[-3:] + [(seg, copy.deepcopy(
                    {name: getattr(self, name) for name in self._STATE}))]
                self._begin(seg, t, q)
            if not self._finished(seg, t, q):
                break
            for part in seg.with_companions():
                part.t_end = t
            self.index += 1
            if seg.kind == 'ramp' and not seg.broke:
                self.failure = (f'joint {seg.joint + 1} never broke away '
                                f'{"up" if seg.direction > 0 else "down"} at pose '
                                f'{math.degrees(seg.pose_rad):+.1f} deg: its ramp reached '
                                f'{self.plan.ramp_limit_v:g} V without a count (static '
                                'friction beyond the motor, or a jammed joint)')
            if seg.kind == 'ramp':
                ff = self._feedforward(q)[seg.joint]
                self._after_ramp(seg)
                if seg.broke and not seg.superseded:
                    key = (seg.joint, seg.direction)
                    first = key not in self._breakaway_v
                    self._breakaway_v.setdefault(key, self.volts[seg.joint] - ff)
                    if not first:
                        self._gravity_log[seg.joint].append((
                            seg.ramp_shape, seg.direction,
                            self.volts[seg.joint] - seg.ramp_ff_v - self._breakaway_v[key]))
                self._hold_from(seg.joint, ff)
        seg = self.segments[self.index] if not self.done else Segment('hold', 0, HANGING)
        probed = None if self.done else self._probed_joint()
        ff = self._feedforward(q)
        volts = [0.0, 0.0]
        moving = {part.joint: part for part in seg.with_companions()} \
            if seg.kind == 'run' else {}
        for j in (0, 1):
            ref, vref = seg.target[j], 0.0
            if j in moving:
                vref = moving[j].direction * moving[j].speed_rad_s
                ref = seg.target[j] + vref * (t - seg.t_start)
            if seg.kind == 'ramp' and j == seg.joint:
                volts[j] = kernel.clamp(self._ramp_voltage(seg, t), -self.vmax, self.vmax)
                continue
            if seg.kind == 'hold' and j == probed and self._arrival(seg, j, q):
                volts[j] = kernel.clamp(ff[j] + self._let_go_correction_v, -self.vmax,
                                        self.vmax)
                continue
            offset = ff[j] + (self.robot.motor.back_emf_v_s_rad * vref)
            # (the joint not probed while the other is: no integration, see _begin)
            dt = 0.0 if probed is not None and j != probed else self.dt
            if j in moving:
                # a run's PID sees the angle and velocity between counts: fed whole counts
                # and a windowed count difference it pushed the joint with a step at every
                # count, and the speed's swings biased each run's mean friction above eq.
                # (42) at its mean speed near vs (the curve is convex there): vs came out
                # up to 7 % high
                q = list(q)
                qd = list(qd)
                q[j] = self._timing[j].angle(t)
                qd[j] = self._timing[j].velocity(t)
            volts[j] = self._pid(j, ref, vref, q, qd, offset, dt)
        self.volts = volts
        return volts[0] / self.v_per_count, volts[1] / self.v_per_count

    def _arrival(self, seg: Segment, j: int, q: tuple) -> bool:
        """Whether the probed joint ``j`` is let go in hold ``seg``: once within
        ``arrive_rad`` of its pose (and until it is pushed twice as far off), it is held
        by its gravity feedforward (with the gravity error learnt so far), its static
        friction carrying only what is left of the model's error, as at its ramp's start;
        a joint that slides off anyway stays with the PID for the rest of the hold. The
        PID's last approach to a pose is a creep against the friction (seen: the last
        0.03 rad in 2 s, the hold ending at its limit with the joint still moving); the
        pose itself need not be met, since the probe records the angles it stood at."""
        off = abs(seg.target[j] - q[j])
        if self._arrived is True and off > 2.0 * self.plan.arrive_rad:
            # its gravity error exceeds its static friction: the PID holds it from here on
            self._arrived = None
            self._hold_from(j, self._feedforward(q)[j])
        elif self._arrived is False and off <= self.plan.arrive_rad:
            self._arrived = True
            self._let_go_correction_v = self._gravity_correction(j, 0.0, q)
        return self._arrived is True

    def _ramp_voltage(self, seg: Segment, t: float) -> float:
        """Fast up to the slow band (if a breakaway was seen before), then slowly."""
        fast, slow = self.plan.approach_rate_v_s, self.plan.slow_ramp_rate_v_s
        elapsed = t - seg.t_start
        if math.isnan(seg.slow_from_v):
            return seg.ramp_v0 + seg.direction * self.plan.ramp_rate_v_s * elapsed
        gap = max(0.0, seg.direction * (seg.slow_from_v - seg.ramp_v0))
        t_fast = gap / fast
        if elapsed <= t_fast:
            return seg.ramp_v0 + seg.direction * fast * elapsed
        return seg.ramp_v0 + seg.direction * (gap + slow * (elapsed - t_fast))

    def _finished(self, seg: Segment, t: float, q: tuple) -> bool:
        elapsed = t - seg.t_start
        if seg.kind == 'hold':
            # a hold before a ramp lasts until both joints have stood still (at most 5 x)
            nxt = self.segments[self.index + 1] if self.index + 1 < len(self.segments) \
                else None
            still = nxt is None or nxt.kind != 'ramp' or \
                min(c.still_for_s(t) for c in self._timing) >= self.plan.still_s
            return elapsed >= seg.duration_s - 1e-9 and (still or
                                                         elapsed >= 5.0 * seg.duration_s)
        if seg.kind == 'run':
            return elapsed >= seg.duration_s - 1e-9
        moved = seg.direction * (math.floor(q[seg.joint] / self.rad_per_count)
                                 - seg.start_counts)
        if moved >= PROBE_FIRST_COUNT and math.isnan(seg.t_moved):
            seg.t_moved = t
        if moved >= self.plan.breakaway_counts:
            seg.broke = True
            return True
        return abs(self._ramp_voltage(seg, t)) >= self.plan.ramp_limit_v


@dataclass
class Record:
    """What the program saw and did, one row per control sample."""

    time: NDArray                   #: [s]
    position: NDArray               #: encoder angles [rad], (n, 2)
    voltage: NDArray                #: bridge voltage applied [V], (n, 2)
    segments: list[Segment] = field(default_factory=list)


def every_sample(sample_time: NDArray, sample_position: NDArray, answered_time: NDArray,
                 answered_voltage: NDArray) -> tuple[NDArray, NDArray, NDArray]:
    """The record on every encoder sample of a realtime run, not only the ones the
    program answered: each sample with the voltage in force after it, the newest one the
    program had commanded at or before it (the bridge answers a sample the program missed
    with the last command again; 0 V before the first). Fitting only the answered rows
    weighted the runs' torque balance by where the host kept up: offline, with 30 % of the
    samples unanswered, Fc came out 13 % off and Fv 85 %; on every sample 0.1 % and
    0.9 %. (time, position, voltage), one row per sample."""
    sample_time = np.asarray(sample_time, dtype=float)
    answered_time = np.asarray(answered_time, dtype=float)
    answered_voltage = np.asarray(answered_voltage, dtype=float).reshape(-1, 2)
    at = np.searchsorted(answered_time, sample_time, side='right') - 1
    voltage = np.zeros((len(sample_time), 2))
    known = at >= 0
    voltage[known] = answered_voltage[at[known]]
    return sample_time, np.asarray(sample_position, dtype=float).reshape(-1, 2), voltage


def run_offline(program: IdentificationProgram, scenario, max_s: float | None = None,
                faults: tuple = ()) -> Record:
    """Run ``program`` against the scenario's plant on the lockstep schedule of
    :class:`twolink_core.sim.simulation.LoopStep` (the program in the controller's place).
    ``faults``: (start_s, seen_s) pairs of a device whose watchdog tripped: from
    ``start_s`` the arm gets 0 V, at ``seen_s`` the fault is reported, the device armed
    again and the program interrupted (:meth:`IdentificationProgram.interrupt`).
    The plant steps through :func:`twolink_core.loop.kernel.plant_step`, compiled (the
    arithmetic of :class:`~twolink_core.model.plant.Plant`, which the graph's plant runs; the
    graph test checks the two bit for bit); LuGre, which is not compiled, through Plant."""
    from twolink_core.loop import kernel
    from twolink_core.model.encoder import Encoder
    from twolink_core.model.motor import pwm_to_voltage
    from twolink_core.model.plant import Plant
    timing = scenario.timing
    robot = scenario.robot
    plant = Plant(robot, timing.plant_period_s, scenario.plant.substeps, HANGING)
    encoder = Encoder(robot.encoder, timing.plant_period_s)
    drv = robot.driver
    limit = max_s if max_s is not None else program.total_s() + 5.0
    n = int(limit / timing.plant_period_s)
    times, qs, vs = [], [], []
    voltage = (0.0, 0.0)
    compiled = robot.friction.model != 'lugre'
    if compiled:
        row = plant_row(robot)
        fr1, fr2 = (kernel.stribeck_row(robot.friction.joint1),
                    kernel.stribeck_row(robot.friction.joint2))
        stribeck_on = robot.friction.model == 'stribeck'
        substeps = plant.substeps
        h = plant.dt_s / substeps
    state = (plant.q1, plant.q2, plant.qd1, plant.qd2)
    for k in range(n):
        q_enc, qd_enc = encoder.measure(state[0], state[1])
        if timing.is_control_step(k):
            t = timing.stamp_ns(k) / 1e9
            if program.done:
                break
            for _start_s, seen_s in faults:
                if seen_s <= t < seen_s + timing.control_period_s:
                    program.interrupt(t)
            pwm = program.command(t, q_enc, qd_enc)
            voltage = (pwm_to_voltage(pwm[0], drv), pwm_to_voltage(pwm[1], drv))
            if any(start_s <= t < seen_s for start_s, seen_s in faults):
                voltage = (0.0, 0.0)               # the device holds its PWM at 0
            times.append(t)
            qs.append(q_enc)
            vs.append(voltage)
        if compiled:
            state = kernel.plant_step(row, fr1, fr2, stribeck_on, substeps, h, voltage[0],
                                      voltage[1], *state)
        else:
            plant.step(*voltage)
            state = (plant.q1, plant.q2, plant.qd1, plant.qd2)
    return Record(np.array(times), np.array(qs), np.array(vs), program.segments)


# -- analysis ------------------------------------------------------------------------------
