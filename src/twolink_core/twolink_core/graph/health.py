"""What a node's ``/diagnostics`` say, ROS-free: the problems it reported recently and
the rates of what it publishes (the node glue is ``twolink_ros.node_support``).

Levels are diagnostic_msgs' (OK 0, WARN 1, ERROR 2). A problem is active while it was
reported within the window: a node that keeps warning stays at WARN or ERROR, and goes
back to OK one window after the last report.
"""
from __future__ import annotations

from dataclasses import dataclass

OK, WARN, ERROR = 0, 1, 2
LEVEL_NAMES = {OK: 'OK', WARN: 'WARN', ERROR: 'ERROR'}


@dataclass
class Problem:
    """One kind of problem: its latest text, level and time, and how often it came."""

    text: str
    level: int
    last_s: float
    count: int = 0


class ProblemLog:
    """Problems by key (a kind of fault), as a node reports them."""

    def __init__(self) -> None:
        self.problems: dict[str, Problem] = {}

    def record(self, key: str, text: str, level: int, now_s: float) -> None:
        """A report of problem ``key`` at ``now_s`` (monotonic seconds)."""
        p = self.problems.get(key)
        if p is None:
            p = self.problems[key] = Problem(text, level, now_s)
        p.text, p.level, p.last_s = text, level, now_s
        p.count += 1

    def active(self, now_s: float, window_s: float) -> list[tuple[str, Problem]]:
        """Problems reported within the window, worst first."""
        live = [(k, p) for k, p in self.problems.items() if now_s - p.last_s <= window_s]
        return sorted(live, key=lambda kp: (-kp[1].level, -kp[1].last_s))

    def level(self, now_s: float, window_s: float) -> int:
        """The worst level within the window (OK with none)."""
        return max((p.level for _, p in self.active(now_s, window_s)), default=OK)


class RateMeter:
    """Per-name rates between successive readings of growing counters."""

    def __init__(self) -> None:
        self._last: dict[str, int] = {}
        self._last_s: float | None = None

    def update(self, counts: dict[str, int], now_s: float) -> dict[str, float]:
        """Counts per second since the previous call (0 on the first)."""
        span = None if self._last_s is None else now_s - self._last_s
        out = {name: ((n - self._last.get(name, 0)) / span if span and span > 0 else 0.0)
               for name, n in counts.items()}
        self._last, self._last_s = dict(counts), now_s
        return out
