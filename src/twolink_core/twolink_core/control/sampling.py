"""What the controller does with each encoder sample, as small ROS-free state machines.

* :class:`ReferenceBuffer`: keeps recent references and finds the one a control sample
  uses (the latest trajectory step at or before the sample's stamp), as the offline loop
  does (:mod:`twolink_core.sim.simulation`).
* :class:`SampleClock`: the interval since the previous control sample, from the stamps.
  In lockstep every control step arrives, in order, so the interval is always the
  control period (the same float the offline loop uses: bit-equal runs). In realtime a
  sample can be missing (the controller takes only the newest encoder sample: a backlog
  is skipped, never worked through), so the interval is the real one, a whole number of
  control periods; after a gap longer than ``max_gap_s`` (the bridge's watchdog has
  zeroed the motors meanwhile) the controller restarts from a clean state instead of
  integrating over the outage.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass

from twolink_core.control.trajectory import ReferenceSample
from twolink_core.timing.rates import LoopTiming


class ReferenceBuffer:
    """Recent references, oldest first, and the matching rule of the lockstep schedule."""

    def __init__(self, timing: LoopTiming, capacity: int | None = None) -> None:
        self.timing = timing
        if capacity is None:
            capacity = 4 * timing.control_divisor // timing.trajectory_divisor + 8
        self._refs: deque[tuple[int, ReferenceSample]] = deque(maxlen=capacity)

    def __len__(self) -> int:
        return len(self._refs)

    def add(self, stamp_ns: int, ref: ReferenceSample) -> None:
        """A new reference stamped ``stamp_ns`` (stamps increase; the stamp gate upstream
        enforces it)."""
        self._refs.append((stamp_ns, ref))

    def clear(self) -> None:
        """Forget every reference (the trajectory's time went back)."""
        self._refs.clear()

    def drop_after(self, stamp_ns: int) -> None:
        """Forget references later than ``stamp_ns`` (an old timeline, after a restart)."""
        kept = [r for r in self._refs if r[0] <= stamp_ns]
        self._refs.clear()
        self._refs.extend(kept)

    def required_stamp(self, sample_ns: int) -> int:
        """Stamp of the trajectory step whose reference the sample at ``sample_ns`` uses."""
        period = self.timing.plant_period_ns
        div = self.timing.trajectory_divisor
        return (sample_ns // period // div) * div * period

    def ready(self, sample_ns: int) -> bool:
        """Whether the reference the sample needs (or a later one) has arrived."""
        return bool(self._refs) and self._refs[-1][0] >= self.required_stamp(sample_ns)

    def for_sample(self, sample_ns: int) -> ReferenceSample | None:
        """The latest reference at or before ``sample_ns`` (None if there is none)."""
        for stamp, ref in reversed(self._refs):
            if stamp <= sample_ns:
                return ref
        return None

    def latest(self) -> ReferenceSample | None:
        """The newest reference (what a late sample falls back to)."""
        return self._refs[-1][1] if self._refs else None


@dataclass(frozen=True)
class SampleInterval:
    """How to run the controller on one sample: its interval, and whether to restart."""

    dt_s: float
    missed: int = 0            #: control samples between the previous one and this one
    restart: bool = False      #: the gap exceeded the limit: start from a clean state


class SampleClock:
    """Intervals between control samples from their stamps (see the module docstring)."""

    def __init__(self, timing: LoopTiming, max_gap_s: float) -> None:
        self.period_ns = timing.control_divisor * timing.plant_period_ns
        self.period_s = timing.control_period_s
        self.max_gap_s = max_gap_s
        self.last_ns: int | None = None
        self.missed = 0                       #: samples missed since the start
        self.restarts = 0

    def reset(self) -> None:
        """The stream restarted (the plant's time went back): no previous sample."""
        self.last_ns = None

    def interval(self, stamp_ns: int) -> SampleInterval:
        """The interval to use for the control sample stamped ``stamp_ns``."""
        last, self.last_ns = self.last_ns, stamp_ns
        if last is None or stamp_ns <= last:
            return SampleInterval(self.period_s)
        steps = (stamp_ns - last) // self.period_ns
        if steps <= 1:
            return SampleInterval(self.period_s)
        self.missed += steps - 1
        if steps * self.period_s > self.max_gap_s:
            self.restarts += 1
            return SampleInterval(self.period_s, steps - 1, restart=True)
        return SampleInterval(steps * self.period_s, steps - 1)
