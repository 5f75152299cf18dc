"""Friction and gravity identification with gravity on, both joints (no ROS): the program
that moves the arm and what it records; the fits are :mod:`twolink_core.ident.fit`'s.

A **program** (:class:`IdentificationProgram`) stands in for the controller: at every
control sample it takes the encoder angles and answers a PWM per joint, the joint under
test moving while the other is held by a PID. It is a pure function of the samples it
is fed, so the same program gives the same record offline (:func:`run_offline`, the
lockstep schedule of :mod:`twolink_core.sim.simulation`) and through the node graph (the
runner feeds it the bridge's encoder samples). What it does, per joint:

* **probes** at ``poses`` poses about the hanging pose, outward from it (the other joint
  hanging too): hold, then a slow open-loop voltage ramp up until the encoder moves
  ``breakaway_counts``, hold again, the same ramp down. Up, the motor torque at breakaway
  is ``G + Fs+``; down, ``G - Fs-``. Each ramp is placed on the breakaway the program
  predicts from the nominal gravity and the probes done so far (it learns the nominal
  model's gravity error), so that it breaks away in its slow part.
* **constant-velocity runs** at ``speeds`` log-spaced speeds per direction: a PID tracks a
  ramp at that speed (gravity feedforward from the nominal model), and the friction is the
  torque balance over a smooth window (:func:`~twolink_core.ident.fit.window_balance`:
  motor torque minus the
  identified gravity and the inertia, from encoder angles only). The window is centred
  on the hanging pose and is long enough for the encoder to resolve the speed
  (``window_counts`` counts). Below the Stribeck velocity sliding is unstable under any
  controller this encoder allows (the friction's negative slope outruns a derivative
  term on a 10 ms count difference): the joint sticks and slips. Such runs are
  recognised by their irregular count intervals, or by lying below the fit's range
  (:func:`~twolink_core.ident.fit.fit_stribeck_runs`), reported, and left out of the fit.

:func:`~twolink_core.ident.fit.analyze` turns a record into the eight eq. (42) parameters
per joint (Fs and the gravity parameters ``g (m1 lg1 + m2 l1)`` and ``g m2 lg2`` of eq.
23-24 from one fit over every probe, :func:`~twolink_core.ident.fit.fit_breakaway`; Fc,
Fv and vs by a least-squares fit of the runs with Fs fixed). Units: SI and radians
throughout; PWM counts only at the program's output.
"""
from __future__ import annotations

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
from twolink_core.model.params import RobotParams

HANGING = (-math.pi / 2.0, 0.0)
#: probes of the hanging pose per direction (their median is Fs)
HANGING_REPEATS = 3
#: a run goes on this long after its window closes
RUN_TAIL_S = 0.05


@dataclass(frozen=True)
class IdentificationPlan(Config):
    """What the identification program does (defaults: about 4 minutes of motion)."""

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
    slow_ramp_band_v: float = spec(0.3, 'See slow_ramp_rate_v_s', lo=0.0, hi=12.0, unit='V')
    ramp_limit_v: float = spec(11.5, 'A ramp that reaches this voltage without moving: '
                               'the joint never broke away', lo=0.5, hi=12.0, unit='V')
    breakaway_counts: int = spec(4, 'Counts moved that end a breakaway ramp', lo=3, hi=50)
    hold_kp: tuple = spec((300.0, 300.0), 'Program PID per joint: proportional gain',
                          unit='V/rad')
    hold_ki: tuple = spec((300.0, 300.0), 'Program PID per joint: integral gain',
                          unit='V/(rad*s)')
    hold_kd: tuple = spec((20.0, 5.0), 'Program PID per joint: derivative gain (on the '
                          'measured velocity)', unit='V*s/rad')
    still_s: float = spec(0.2, 'A ramp starts only after the joint stood still this long',
                          lo=0.0, hi=5.0, unit='s')
    joints: tuple = spec((1, 2), 'Joints to identify (1, 2)')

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


def build_segments(plan: IdentificationPlan, rad_per_count: float) -> list[Segment]:
    """The program as a list of segments: per joint, the probes, then the runs."""
    out: list[Segment] = []
    for jn in plan.joints:
        j = jn - 1
        # outward from the hanging pose, alternating sides: each probe's breakaway is
        # predicted from the ones nearer the hanging pose (see IdentificationProgram)
        order = sorted(plan.pose_list(j), key=lambda p: (round(abs(p), 12), p))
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
        for speed in plan.speed_list(j):
            lead, window = plan.lead_and_window_s(j, float(speed), rad_per_count)
            for direction in (1.0, -1.0):
                start = list(HANGING)
                start[j] -= direction * speed * (lead + window / 2.0)
                out.append(Segment('hold', j, tuple(start), duration_s=plan.settle_s))
                out.append(Segment('run', j, tuple(start), direction=direction,
                                   speed_rad_s=float(speed), window_s=window,
                                   duration_s=lead + window + RUN_TAIL_S))
    out.append(Segment('hold', 0, HANGING, duration_s=plan.settle_s))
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
        self.segments = build_segments(plan, self.rad_per_count)
        self.index = 0
        self.pids = [Pid(PidGains(p=plan.hold_kp[j], i=plan.hold_ki[j], d=plan.hold_kd[j],
                                  u_clamp_max=self.vmax, u_clamp_min=-self.vmax))
                     for j in range(2)]
        self._counts = [0, 0]
        self._still_since = [0.0, 0.0]
        #: breakaway voltage beyond the gravity feedforward seen first, per joint and side
        self._breakaway_v: dict[tuple[int, float], float] = {}
        #: per joint, the finished probes' gravity shape at their pose, direction and how
        #: far their breakaway lay from the nominal prediction [V] (see _gravity_correction)
        self._gravity_log: list[list[tuple[list, float, float]]] = [[], []]
        self.volts = [0.0, 0.0]
        #: why the program stopped early (a joint that never broke away), or None
        self.failure: str | None = None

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
        more than 3 x the median residual off; 0 before any."""
        log = self._gravity_log[j]
        if not log:
            return 0.0
        rows = np.array([list(shape) + [1.0 if d > 0 else 0.0, 1.0 if d < 0 else 0.0]
                         for shape, d, _ in log])
        errs = np.array([err for _, _, err in log])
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

    def _pid(self, j: int, ref: float, vref: float, q: tuple, qd: tuple,
             offset: float) -> float:
        u = self.pids[j].update(ref - q[j], self.dt, error_dot=vref - qd[j], offset=offset)
        return kernel.clamp(u + offset, -self.vmax, self.vmax)

    def _begin(self, seg: Segment, t: float, q: tuple) -> None:
        seg.t_start = t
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
            if seen is not None:
                seg.slow_from_v = ff + seen - seg.direction * self.plan.slow_ramp_band_v

    def _hold_from(self, j: int, offset: float) -> None:
        """Bumpless hand-over to the PID: its integral takes the voltage in force."""
        self.pids[j].reset()
        self.pids[j].i_term = self.volts[j] - offset

    def command(self, t: float, q: tuple, qd: tuple) -> tuple[float, float]:
        """PWM counts for both joints at control sample ``t`` [s] with encoder angles ``q``
        and velocities ``qd``."""
        for j in (0, 1):
            counts = int(math.floor(q[j] / self.rad_per_count))
            if counts != self._counts[j]:
                self._counts[j] = counts
                self._still_since[j] = t
        while not self.done:
            seg = self.segments[self.index]
            if math.isnan(seg.t_start):
                self._begin(seg, t, q)
            if not self._finished(seg, t, q):
                break
            seg.t_end = t
            self.index += 1
            if seg.kind == 'ramp' and not seg.broke:
                self.failure = (f'joint {seg.joint + 1} never broke away '
                                f'{"up" if seg.direction > 0 else "down"} at pose '
                                f'{math.degrees(seg.pose_rad):+.1f} deg: its ramp reached '
                                f'{self.plan.ramp_limit_v:g} V without a count (static '
                                'friction beyond the motor, or a jammed joint)')
            if seg.kind == 'ramp':
                ff = self._feedforward(q)[seg.joint]
                if seg.broke:
                    key = (seg.joint, seg.direction)
                    first = key not in self._breakaway_v
                    self._breakaway_v.setdefault(key, self.volts[seg.joint] - ff)
                    if not first:
                        self._gravity_log[seg.joint].append((
                            seg.ramp_shape, seg.direction,
                            self.volts[seg.joint] - seg.ramp_ff_v - self._breakaway_v[key]))
                self._hold_from(seg.joint, ff)
        seg = self.segments[self.index] if not self.done else Segment('hold', 0, HANGING)
        ff = self._feedforward(q)
        volts = [0.0, 0.0]
        for j in (0, 1):
            ref, vref = seg.target[j], 0.0
            if seg.kind == 'run' and j == seg.joint:
                ref = seg.target[j] + seg.direction * seg.speed_rad_s * (t - seg.t_start)
                vref = seg.direction * seg.speed_rad_s
            if seg.kind == 'ramp' and j == seg.joint:
                volts[j] = kernel.clamp(self._ramp_voltage(seg, t), -self.vmax, self.vmax)
                continue
            offset = ff[j] + (self.robot.motor.back_emf_v_s_rad * vref)
            volts[j] = self._pid(j, ref, vref, q, qd, offset)
        self.volts = volts
        return volts[0] / self.v_per_count, volts[1] / self.v_per_count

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
            # a hold before a ramp lasts until the joint has stood still (at most 5 x)
            nxt = self.segments[self.index + 1] if self.index + 1 < len(self.segments) \
                else None
            still = nxt is None or nxt.kind != 'ramp' or \
                t - self._still_since[nxt.joint] >= self.plan.still_s
            return elapsed >= seg.duration_s - 1e-9 and (still or
                                                         elapsed >= 5.0 * seg.duration_s)
        if seg.kind == 'run':
            return elapsed >= seg.duration_s - 1e-9
        moved = seg.direction * (math.floor(q[seg.joint] / self.rad_per_count)
                                 - seg.start_counts)
        if moved >= self.plan.breakaway_counts:
            seg.broke = True
            return True
        return abs(self.volts[seg.joint]) >= self.plan.ramp_limit_v


@dataclass
class Record:
    """What the program saw and did, one row per control sample."""

    time: NDArray                   #: [s]
    position: NDArray               #: encoder angles [rad], (n, 2)
    voltage: NDArray                #: bridge voltage applied [V], (n, 2)
    segments: list[Segment] = field(default_factory=list)


def run_offline(program: IdentificationProgram, scenario, max_s: float | None = None
                ) -> Record:
    """Run ``program`` against the scenario's plant on the lockstep schedule of
    :class:`twolink_core.sim.simulation.LoopStep` (the program in the controller's place).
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
            pwm = program.command(t, q_enc, qd_enc)
            voltage = (pwm_to_voltage(pwm[0], drv), pwm_to_voltage(pwm[1], drv))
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
