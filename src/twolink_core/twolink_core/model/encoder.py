"""Quadrature encoder model: what the bridge reports instead of the plant's true angles.

Position is quantised to whole counts (``floor(q / rad_per_count)``: a counter that was
zeroed at q = 0). Velocity is the count difference over a moving window of
``velocity_window_s``, the usual estimate on a microcontroller; with 6533 counts/rev and a
10 ms window one count is about 0.096 rad/s, which sets the compensator's dead zone.
"""
from __future__ import annotations

from collections import deque
import math

from twolink_core.errors import ParameterError
from twolink_core.loop import kernel
from twolink_core.model.params import EncoderParams


class Encoder:
    """Two-joint encoder sampled once per plant step."""

    def __init__(self, params: EncoderParams, sample_period_s: float) -> None:
        if not (math.isfinite(sample_period_s) and sample_period_s > 0.0):
            raise ParameterError('sample_period_s', sample_period_s, 'must be positive')
        window = params.velocity_window_s / sample_period_s
        if window < 1.0 - 1e-9:
            raise ParameterError('encoder.velocity_window_s', params.velocity_window_s,
                                 f'must be at least one sample ({sample_period_s} s)')
        self.params = params
        self.sample_period_s = sample_period_s
        self.window_steps = max(1, int(round(window)))
        self.reset()

    def reset(self) -> None:
        """Forget the velocity history (e.g. after the plant restarts)."""
        self._history: deque[tuple[int, int, int]] = deque(maxlen=self.window_steps + 1)
        self._step = -1

    def counts(self, q: float) -> int:
        """Counter value for a true angle (:func:`twolink_core.loop.kernel.encoder_counts`)."""
        return kernel.encoder_counts(q, self.params.rad_per_count)

    def measure(self, q1: float, q2: float, step: int | None = None
                ) -> tuple[tuple[float, float], tuple[float, float]]:
        """Quantised positions and windowed velocity estimates for true angles.

        ``step`` is the sample's plant step; by default the next one. Given, a sample after
        missing ones (realtime) still gets its velocity over the window's real span.
        """
        return self.measure_counts(self.counts(q1), self.counts(q2), step)

    def measure_counts(self, c1: int, c2: int, step: int | None = None
                       ) -> tuple[tuple[float, float], tuple[float, float]]:
        """:meth:`measure` from counter values (a real encoder's, through the device)."""
        step = self._step + 1 if step is None else step
        self._step = step
        c = (c1, c2)
        while self._history and step - self._history[0][2] >= self.window_steps:
            if len(self._history) == 1 or step - self._history[1][2] < self.window_steps:
                break                          # keep the newest sample a window back
            self._history.popleft()
        self._history.append((c[0], c[1], step))
        oldest = self._history[0]
        span = (step - oldest[2]) * self.sample_period_s
        rpc = self.params.rad_per_count
        vel = (kernel.encoder_velocity(c[0], oldest[0], span, rpc),
               kernel.encoder_velocity(c[1], oldest[1], span, rpc))
        return (c[0] * rpc, c[1] * rpc), vel


class CountInterpolator:
    """One joint's angle and velocity between encoder counts, from when the counts changed
    (the 1/T method): the velocity is one count over the last interval between count
    changes (or over the time since the last change, once that is longer: the joint has
    slowed), the angle the count's edge where it was entered plus that velocity times the
    time since, kept inside the count.

    At slow speeds a count difference over a fixed window is 0 or one count per window
    (0.096 rad/s at 10 ms), and an angle a whole count: a controller fed those pushes a
    slowly sliding joint with a step at every count. Fed these instead, the identification's
    runs near the Stribeck velocity swing four times less in speed (measured against the
    plant's true state: 0.0027 instead of 0.010 rad/s about 0.033 rad/s)."""

    def __init__(self, rad_per_count: float) -> None:
        self.rad_per_count = rad_per_count
        self.count = 0
        self.changed_at_s = 0.0        #: when the count last changed
        self.interval_s = math.inf     #: the last interval between changes, per count
        self.direction = 1.0           #: of the last change

    def update(self, t_s: float, q: float) -> None:
        """Take the encoder angle ``q`` [rad] (a whole count) sampled at ``t_s``; a
        sample older than the last change is not taken (seen: another graph's samples in
        the same domain)."""
        count = int(round(q / self.rad_per_count))
        if count != self.count and t_s >= self.changed_at_s:
            step = count - self.count
            self.direction = 1.0 if step > 0 else -1.0
            self.interval_s = (t_s - self.changed_at_s) / abs(step)
            self.count = count
            self.changed_at_s = t_s

    def still_for_s(self, t_s: float) -> float:
        """How long the count has not changed at ``t_s``."""
        return t_s - self.changed_at_s

    def velocity(self, t_s: float) -> float:
        """The velocity estimate at ``t_s`` [rad/s] (0 before two changes were seen)."""
        interval = max(self.interval_s, self.still_for_s(t_s))
        if interval <= 0.0:
            return 0.0          # two changes at one stamp: no interval to speak of
        return self.direction * self.rad_per_count / interval

    def angle(self, t_s: float) -> float:
        """The angle estimate at ``t_s`` [rad], inside the current count."""
        rpc = self.rad_per_count
        low = self.count * rpc
        edge = low if self.direction > 0 else low + rpc
        return min(max(edge + self.velocity(t_s) * self.still_for_s(t_s), low), low + rpc)
