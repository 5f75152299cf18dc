"""Order gates for the loop's stamped streams (ROS-free)."""
from __future__ import annotations

from twolink_core.errors import InputError


class StampGate:
    """Order check for one stamped loop stream (the plant publishes every step, in order).

    ``check(stamp)`` returns ``'new'`` for the next sample (``last + period``),
    ``'duplicate'`` for the one already seen, and ``'restart'`` for stamp 0 (a restarted
    plant begins there) or when ``resync_after`` consecutive out-of-sequence messages
    continue each other (messages were lost, or the stream restarted elsewhere). Any other
    stamp - off the step grid, older than the last, skipping ahead - raises
    :class:`InputError`, so a stray or rogue message can neither derail the loop nor
    reset it. What it cannot catch: a foreign publisher sending exactly the next stamp or
    0 (rclpy's MessageInfo carries no sender identity; keep foreign publishers off the
    loop topics, e.g. with SROS2; ``twolink_ros.node_support.InputWatch`` warns when
    a loop topic has more publishers than expected).
    """

    def __init__(self, period_ns: int, resync_after: int = 3, max_gap_steps: int = 0) -> None:
        self.period_ns = period_ns
        self.resync_after = resync_after
        #: realtime: a stamp that skips at most this many samples is the next sample after
        #: lost ones (counted in :attr:`skipped`), not an error; lockstep sees every step,
        #: so 0 there. A longer jump is rejected (a rogue far-future stamp cannot take
        #: over) until the resync rule sees the stream continue from there.
        self.max_gap_steps = max_gap_steps
        self.skipped = 0
        self.last_ns = -1
        self._candidate_ns = -1
        self._candidate_run = 0

    def check(self, stamp_ns: int, field: str = 'header.stamp') -> str:
        if stamp_ns % self.period_ns:
            raise InputError(f'{field}: {stamp_ns} ns is not on the {self.period_ns} ns '
                               'step grid')
        last = self.last_ns
        if last < 0 or stamp_ns == last + self.period_ns:
            return self._accept(stamp_ns, 'new')
        if stamp_ns == last:
            return 'duplicate'
        if stamp_ns == 0:
            return self._accept(stamp_ns, 'restart')
        gap = (stamp_ns - last) // self.period_ns - 1
        if 0 < gap <= self.max_gap_steps:
            self.skipped += gap
            return self._accept(stamp_ns, 'new')
        if stamp_ns == self._candidate_ns + self.period_ns:
            self._candidate_run += 1
        else:
            self._candidate_run = 1
        self._candidate_ns = stamp_ns
        if self._candidate_run >= self.resync_after:
            return self._accept(stamp_ns, 'restart')
        if stamp_ns < last:
            raise InputError(f'{field}: {stamp_ns / 1e9:.6f} s is older than the last '
                               f'sample ({last / 1e9:.6f} s)')
        raise InputError(f'{field}: {stamp_ns / 1e9:.6f} s skips '
                           f'{(stamp_ns - last) // self.period_ns - 1} steps after '
                           f'{last / 1e9:.6f} s')

    def _accept(self, stamp_ns: int, verdict: str) -> str:
        self.last_ns = stamp_ns
        self._candidate_ns = -1
        self._candidate_run = 0
        return verdict
