"""Message conversion and validation at the node edges.

The nodes take and publish the loop's messages as CDR bytes (:mod:`twolink_core.wire.cdr`),
so no rclpy message object is built on the hot path. Every inbound message is checked
before anything reaches the core: well-formed bytes, names, array lengths, finiteness
and range. A bad message raises :class:`MessageError` naming the field; nodes log it
(throttled) and drop the message.
"""
from __future__ import annotations

from collections.abc import Sequence
import math

from builtin_interfaces.msg import Time
from sensor_msgs.msg import JointState

from twolink_core.errors import InputError
from twolink_core.interfaces import JOINT_NAMES
from twolink_core.timing.rates import NS_PER_S
from twolink_core.wire.cdr import CdrError
from twolink_core.wire.cdr import JointStateCodec
from twolink_core.wire.cdr import JointStateData
from twolink_core.wire.cdr import decode_clock
from twolink_core.wire.cdr import decode_float64

#: Anything beyond this magnitude is garbage, whatever the field (rad, rad/s, N*m).
MAX_ABS_VALUE = 1.0e6


#: An inbound message failed validation; the text names the field (the core's error, so
#: the core's stream gates and codecs raise the same).
MessageError = InputError


def stamp_to_ns(stamp: Time) -> int:
    """builtin_interfaces/Time to integer nanoseconds."""
    return stamp.sec * NS_PER_S + stamp.nanosec


def ns_to_stamp(ns: int, stamp: Time | None = None) -> Time:
    """Integer nanoseconds to builtin_interfaces/Time."""
    stamp = stamp if stamp is not None else Time()
    stamp.sec, stamp.nanosec = divmod(int(ns), NS_PER_S)
    return stamp


#: The loop's JointStates: names in :data:`JOINT_NAMES` order, no frame id.
JOINT_STATE_CODEC = JointStateCodec(JOINT_NAMES)


def make_joint_state(stamp_ns: int, position: Sequence[float], velocity: Sequence[float],
                     effort: Sequence[float] = (), frame_id: str = '') -> JointState:
    """A JointState message object for the two joints (for probes and tests; the nodes
    publish :func:`joint_state_bytes`)."""
    msg = JointState()
    ns_to_stamp(stamp_ns, msg.header.stamp)
    msg.header.frame_id = frame_id
    msg.name = list(JOINT_NAMES)
    msg.position = [float(v) for v in position]
    msg.velocity = [float(v) for v in velocity]
    msg.effort = [float(v) for v in effort]
    return msg


def joint_state_bytes(stamp_ns: int, position: Sequence[float], velocity: Sequence[float],
                      effort: Sequence[float] = ()) -> bytes:
    """The serialized JointState of the two joints, as the nodes publish it."""
    return JOINT_STATE_CODEC.encode(stamp_ns, position, velocity, effort)


def _values(data: JointStateData, field: str, order: list[int] | None,
            required: bool) -> tuple:
    """One array of ``data`` in :data:`JOINT_NAMES` order (``order``: where each joint is;
    None: already in that order), checked finite and within :data:`MAX_ABS_VALUE`."""
    values = getattr(data, field)
    if len(values) == 0:
        if required:
            raise MessageError(f'{field}: empty, {len(JOINT_NAMES)} values required')
        return ()
    if len(values) != len(data.name):
        raise MessageError(f'{field}: {len(values)} values for {len(data.name)} names')
    out = tuple(values) if order is None else tuple(values[i] for i in order)
    for value in out:
        if not -MAX_ABS_VALUE <= value <= MAX_ABS_VALUE:      # also false for NaN
            _refuse_value(field, out)
    return out


def _refuse_value(field: str, values: tuple) -> None:
    """The MessageError for the first value that is not finite or out of range."""
    for name, value in zip(JOINT_NAMES, values):
        if not math.isfinite(value):
            raise MessageError(f'{field}[{name}]: not finite ({value})')
        if abs(value) > MAX_ABS_VALUE:
            raise MessageError(f'{field}[{name}]: out of range ({value:g})')


def parse_joint_state(raw: bytes, need: Sequence[str] = ('position', 'velocity'),
                      optional: Sequence[str] = ()) -> tuple[int, dict[str, tuple]]:
    """Validated (stamp_ns, {field: (joint1, joint2)}) from a serialized JointState;
    joints may come in any order.

    Fields in ``need`` must be present; every other array that is present is validated
    too (a message is accepted or rejected whole). Malformed bytes are rejected too.
    """
    try:
        data = JOINT_STATE_CODEC.decode(raw)
    except CdrError as err:
        raise MessageError(f'malformed JointState: {err}') from None
    order = None                          # the loop's own order: nothing to reorder
    if data.name != JOINT_NAMES:
        names = list(data.name)
        if sorted(names) != sorted(JOINT_NAMES) or len(names) != len(JOINT_NAMES):
            raise MessageError(f'name: expected {list(JOINT_NAMES)}, got {names}')
        order = [names.index(j) for j in JOINT_NAMES]
    if data.stamp_ns < 0:
        raise MessageError(f'header.stamp: negative ({data.stamp_ns / 1e9:g} s)')
    out = {field: _values(data, field, order, True) for field in need}
    for field in ('position', 'velocity', 'effort'):
        if field not in out:
            values = _values(data, field, order, False)
            if field in optional:
                out[field] = values
    return data.stamp_ns, out


def parse_float64(raw: bytes, field: str, limit: float) -> float:
    """A serialized std_msgs/Float64, finite and within [-limit, limit]."""
    try:
        value = decode_float64(raw)
    except CdrError as err:
        raise MessageError(f'{field}: malformed Float64 ({err})') from None
    return check_scalar(value, field, limit)


def parse_clock(raw: bytes, field: str = 'clock') -> int:
    """A serialized rosgraph_msgs/Clock: its time [ns], never negative."""
    try:
        stamp = decode_clock(raw)
    except CdrError as err:
        raise MessageError(f'{field}: malformed Clock ({err})') from None
    if stamp < 0:
        raise MessageError(f'{field}: negative ({stamp / 1e9:g} s)')
    return stamp


def check_scalar(value: float, field: str, limit: float) -> float:
    """A finite scalar within [-limit, limit], else :class:`MessageError`."""
    if not math.isfinite(value):
        raise MessageError(f'{field}: not finite ({value})')
    if abs(value) > limit:
        raise MessageError(f'{field}: {value:g} outside [-{limit:g}, {limit:g}]')
    return float(value)
