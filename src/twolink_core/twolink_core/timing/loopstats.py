"""Realtime loop figures kept by the nodes themselves (ROS-free): how late the plant's
steps were, and how long a control sample took to become a motor voltage.

Both use the node's own monotonic clock, so no probe's scheduling enters the figures.
"""
from __future__ import annotations

import numpy as np


class LatencyStats:
    """Latencies [s] of answered samples, and the samples nobody answered."""

    def __init__(self, capacity: int = 1_000_000) -> None:
        self._values = np.empty(capacity)
        self.count = 0
        self.unanswered = 0

    def add(self, seconds: float) -> None:
        """One answered sample (kept up to ``capacity``, counted always)."""
        if self.count < len(self._values):
            self._values[self.count] = seconds
        self.count += 1

    def summary(self) -> dict:
        """count, unanswered, and p50 / p99 / max in milliseconds (NaN with no samples)."""
        kept = self._values[:min(self.count, len(self._values))] * 1e3
        if not len(kept):
            return {'count': 0, 'unanswered': self.unanswered, 'p50_ms': float('nan'),
                    'p99_ms': float('nan'), 'max_ms': float('nan')}
        return {'count': self.count, 'unanswered': self.unanswered,
                'p50_ms': float(np.percentile(kept, 50)),
                'p99_ms': float(np.percentile(kept, 99)), 'max_ms': float(kept.max())}


class SampleAnswers:
    """Pairs each control sample the bridge sends with the first command after it, per
    joint (a PWM message carries no stamp; in realtime a command answers the newest
    sample): its latency, or, if the next sample comes first, an unanswered sample."""

    def __init__(self, joints: int = 2) -> None:
        self.stats = LatencyStats()
        self._sent_at: float | None = None
        self._open = [False] * joints

    def sample_sent(self, now: float) -> None:
        """A control sample went out at ``now``."""
        if self._sent_at is not None and any(self._open):
            self.stats.unanswered += 1
        self._sent_at = now
        self._open = [True] * len(self._open)

    def command(self, joint: int, now: float) -> None:
        """A command for ``joint`` arrived at ``now``; the first joint's answer counts."""
        if self._sent_at is None or not self._open[joint]:
            return
        if all(self._open):
            self.stats.add(now - self._sent_at)
        self._open[joint] = False
