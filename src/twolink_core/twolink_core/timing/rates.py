"""Loop rates of the graph, in one validated object shared by every node and the simulator.

Time is kept as integer nanoseconds (``k * plant_period_ns``) so that the nodes, the
offline simulator and the bag all agree on every sample instant exactly.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

from twolink_core.config import Config
from twolink_core.config import spec
from twolink_core.errors import ParameterError

NS_PER_S = 1_000_000_000
LOOP_MODES = ('lockstep', 'realtime')


@dataclass(frozen=True)
class LoopTiming(Config):
    """Plant, controller and trajectory rates; the latter two divide the plant rate."""

    plant_rate_hz: float = spec(1000.0, 'Plant integration and joint_states rate',
                                lo=1.0, hi=100000.0, unit='Hz')
    control_rate_hz: float = spec(1000.0, 'Controller rate (plant rate / integer)',
                                  lo=0.1, hi=100000.0, unit='Hz')
    trajectory_rate_hz: float = spec(1000.0, 'Reference rate (plant rate / integer)',
                                     lo=0.1, hi=100000.0, unit='Hz')
    mode: str = spec('lockstep', 'lockstep: the plant steps when the commands for the step '
                     'have arrived (deterministic); realtime: wall-clock plant timer with a '
                     'zero-order hold on the latest command', choices=LOOP_MODES)
    command_timeout_s: float = spec(0.25, 'realtime watchdog: with no fresh command for '
                                    'this long (wall clock) the voltage goes to 0 V',
                                    lo=0.001, hi=60.0, unit='s')
    max_recorder_lag_steps: int = spec(200, 'lockstep flow control: the plant waits while '
                                       'a recorder is more than this many steps behind '
                                       '(the writers keep 1000 messages per topic)',
                                       lo=1, hi=900)
    realtime_priority: int = spec(50, 'realtime mode: SCHED_FIFO priority (1-99) of the '
                                  'process running the plant, the stand-in for the device '
                                  '(its 1 kHz timer then keeps time as a bare loop does); the '
                                  'processes of the controller and the bridge run 10 lower. 0: '
                                  'normal scheduling. Without the right to it (CAP_SYS_NICE or '
                                  'an rtprio limit) a node warns and runs normally',
                                  lo=0, hi=99)
    lockstep_timeout_s: float = spec(2.0, 'lockstep watchdog: a step whose command has not '
                                     'arrived after this long (wall clock) gets 0 V. Large, '
                                     'so that a stalled process on a loaded machine never '
                                     'changes the simulation', lo=0.001, hi=600.0, unit='s')

    live_feed_hz: float = spec(0.0, 'the live view\'s feed: each stream it shows is also '
                               'published, decimated to this rate of graph time, on '
                               'live/<topic> (twolink up --foxglove sets it to '
                               '--foxglove-rate). 0: no feed', lo=0.0, hi=100000.0, unit='Hz')

    def validate(self) -> None:
        if self.live_feed_hz > self.plant_rate_hz:
            raise ParameterError('live_feed_hz', self.live_feed_hz,
                                 f'must not exceed plant_rate_hz ({self.plant_rate_hz})')
        period = NS_PER_S / self.plant_rate_hz
        if abs(period - round(period)) > 1e-6:
            raise ParameterError('plant_rate_hz', self.plant_rate_hz,
                                 'period must be a whole number of nanoseconds')
        for name in ('control_rate_hz', 'trajectory_rate_hz'):
            rate = getattr(self, name)
            ratio = self.plant_rate_hz / rate
            if rate > self.plant_rate_hz or abs(ratio - round(ratio)) > 1e-9:
                raise ParameterError(name, rate, f'must divide plant_rate_hz '
                                     f'({self.plant_rate_hz}) by a whole number')

    @cached_property
    def plant_period_ns(self) -> int:
        """Plant step in integer nanoseconds (computed once: every node asks per step)."""
        return int(round(NS_PER_S / self.plant_rate_hz))

    @property
    def live_feed_period_ns(self) -> int:
        """The live feed's period in integer nanoseconds of graph time (0: no feed)."""
        return int(round(NS_PER_S / self.live_feed_hz)) if self.live_feed_hz > 0 else 0

    @property
    def plant_period_s(self) -> float:
        """Plant step in seconds."""
        return self.plant_period_ns / NS_PER_S

    @property
    def control_divisor(self) -> int:
        """Plant steps per controller sample."""
        return int(round(self.plant_rate_hz / self.control_rate_hz))

    @property
    def trajectory_divisor(self) -> int:
        """Plant steps per reference sample."""
        return int(round(self.plant_rate_hz / self.trajectory_rate_hz))

    @property
    def control_period_s(self) -> float:
        """Controller sample period in seconds."""
        return self.control_divisor * self.plant_period_ns / NS_PER_S

    def max_gap_steps(self, period_ns: int) -> int:
        """Samples of a stream with this period that may be missing before the next one is
        still taken as its successor: none in lockstep (every step arrives), up to the
        realtime watchdog's timeout in realtime."""
        if self.mode == 'lockstep':
            return 0
        return int(round(self.command_timeout_s * NS_PER_S)) // period_ns

    def stamp_ns(self, step: int) -> int:
        """Time of plant step ``step`` in nanoseconds."""
        return step * self.plant_period_ns

    def is_control_step(self, step: int) -> bool:
        """Whether the controller samples at plant step ``step``."""
        return step % self.control_divisor == 0

    def is_trajectory_step(self, step: int) -> bool:
        """Whether the trajectory publishes at plant step ``step``."""
        return step % self.trajectory_divisor == 0
