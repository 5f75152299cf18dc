"""Message conversion and validation at the node edges.

Every inbound message is checked before anything reaches the core: names, array
lengths, finiteness and range. A bad message raises :class:`MessageError` naming the field;
nodes log it (throttled) and drop the message.
"""
from __future__ import annotations

import math
from typing import Sequence

from builtin_interfaces.msg import Time
from sensor_msgs.msg import JointState

from twolink_core.interfaces import JOINT_NAMES
from twolink_core.timing import NS_PER_S

#: Anything beyond this magnitude is garbage, whatever the field (rad, rad/s, N*m).
MAX_ABS_VALUE = 1.0e6


class MessageError(ValueError):
    """An inbound message failed validation; the text names the field."""


def stamp_to_ns(stamp: Time) -> int:
    """builtin_interfaces/Time to integer nanoseconds."""
    return stamp.sec * NS_PER_S + stamp.nanosec


def ns_to_stamp(ns: int, stamp: Time | None = None) -> Time:
    """Integer nanoseconds to builtin_interfaces/Time."""
    stamp = stamp if stamp is not None else Time()
    stamp.sec, stamp.nanosec = divmod(int(ns), NS_PER_S)
    return stamp


def make_joint_state(stamp_ns: int, position: Sequence[float], velocity: Sequence[float],
                     effort: Sequence[float] = (), frame_id: str = '') -> JointState:
    """A JointState for the two joints (names from :data:`JOINT_NAMES`)."""
    msg = JointState()
    ns_to_stamp(stamp_ns, msg.header.stamp)
    msg.header.frame_id = frame_id
    msg.name = list(JOINT_NAMES)
    msg.position = [float(v) for v in position]
    msg.velocity = [float(v) for v in velocity]
    msg.effort = [float(v) for v in effort]
    return msg


def _values(msg: JointState, field: str, order: list[int], required: bool) -> tuple:
    data = getattr(msg, field)
    if len(data) == 0:
        if required:
            raise MessageError(f'{field}: empty, {len(order)} values required')
        return ()
    if len(data) != len(msg.name):
        raise MessageError(f'{field}: {len(data)} values for {len(msg.name)} names')
    out = tuple(float(data[i]) for i in order)
    for name, value in zip(JOINT_NAMES, out):
        if not math.isfinite(value):
            raise MessageError(f'{field}[{name}]: not finite ({value})')
        if abs(value) > MAX_ABS_VALUE:
            raise MessageError(f'{field}[{name}]: out of range ({value:g})')
    return out


def parse_joint_state(msg: JointState, need: Sequence[str] = ('position', 'velocity'),
                      optional: Sequence[str] = ()) -> tuple[int, dict[str, tuple]]:
    """Validated (stamp_ns, {field: (joint1, joint2)}); joints may come in any order.

    Fields in ``need`` must be present; every other array that is present is validated
    too (a message is accepted or rejected whole).
    """
    names = list(msg.name)
    if sorted(names) != sorted(JOINT_NAMES) or len(names) != len(JOINT_NAMES):
        raise MessageError(f'name: expected {list(JOINT_NAMES)}, got {names}')
    order = [names.index(j) for j in JOINT_NAMES]
    stamp = msg.header.stamp
    if stamp.sec < 0:
        raise MessageError(f'header.stamp: negative ({stamp.sec} s)')
    out = {field: _values(msg, field, order, True) for field in need}
    for field in ('position', 'velocity', 'effort'):
        if field not in out:
            values = _values(msg, field, order, False)
            if field in optional:
                out[field] = values
    return stamp_to_ns(stamp), out


class StampGate:
    """Order check for one stamped loop stream (the plant publishes every step, in order).

    ``check(stamp)`` returns ``'new'`` for the next sample (``last + period``),
    ``'duplicate'`` for the one already seen, and ``'restart'`` for stamp 0 (a restarted
    plant begins there) or when ``resync_after`` consecutive out-of-sequence messages
    continue each other (messages were lost, or the stream restarted elsewhere). Any other
    stamp - off the step grid, older than the last, skipping ahead - raises
    :class:`MessageError`, so a stray or rogue message can neither derail the loop nor
    reset it. What it cannot catch: a foreign publisher sending exactly the next stamp or
    0 (rclpy's MessageInfo carries no sender identity; keep foreign publishers off the
    loop topics, e.g. with SROS2; :class:`~twolink_ros.node_support.InputWatch` warns when
    a loop topic has more publishers than expected).
    """

    def __init__(self, period_ns: int, resync_after: int = 3) -> None:
        self.period_ns = period_ns
        self.resync_after = resync_after
        self.last_ns = -1
        self._candidate_ns = -1
        self._candidate_run = 0

    def check(self, stamp_ns: int, field: str = 'header.stamp') -> str:
        if stamp_ns % self.period_ns:
            raise MessageError(f'{field}: {stamp_ns} ns is not on the {self.period_ns} ns '
                               'step grid')
        last = self.last_ns
        if last < 0 or stamp_ns == last + self.period_ns:
            return self._accept(stamp_ns, 'new')
        if stamp_ns == last:
            return 'duplicate'
        if stamp_ns == 0:
            return self._accept(stamp_ns, 'restart')
        if stamp_ns == self._candidate_ns + self.period_ns:
            self._candidate_run += 1
        else:
            self._candidate_run = 1
        self._candidate_ns = stamp_ns
        if self._candidate_run >= self.resync_after:
            return self._accept(stamp_ns, 'restart')
        if stamp_ns < last:
            raise MessageError(f'{field}: {stamp_ns / 1e9:.6f} s is older than the last '
                               f'sample ({last / 1e9:.6f} s)')
        raise MessageError(f'{field}: {stamp_ns / 1e9:.6f} s skips '
                           f'{(stamp_ns - last) // self.period_ns - 1} steps after '
                           f'{last / 1e9:.6f} s')

    def _accept(self, stamp_ns: int, verdict: str) -> str:
        self.last_ns = stamp_ns
        self._candidate_ns = -1
        self._candidate_run = 0
        return verdict


def check_scalar(value: float, field: str, limit: float) -> float:
    """A finite scalar within [-limit, limit], else :class:`MessageError`."""
    if not math.isfinite(value):
        raise MessageError(f'{field}: not finite ({value})')
    if abs(value) > limit:
        raise MessageError(f'{field}: {value:g} outside [-{limit:g}, {limit:g}]')
    return float(value)
