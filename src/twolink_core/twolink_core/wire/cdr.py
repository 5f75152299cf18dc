"""The graph's messages as CDR bytes, the way they travel and sit in bags (ROS-free).

One implementation of the wire layout of the loop's messages, used everywhere a message
is handled as bytes: the nodes publish and take them raw (no rclpy message objects on
the loop's hot path: building, serializing and deserializing those cost most of a
node's time), the recorder and the probes read stamps from them, the bag reader decodes
them. Layout: XCDR1 little endian, as rmw_fastrtps writes it (4-byte encapsulation
header, then the fields, each primitive aligned to its size relative to the byte after
the header). Padding between fields is written as zeros (Fast CDR leaves it unset), and a
message ends with its last field: the minimal encoding, which rosbags (and so
``rosbags-convert``) requires and rclpy reads. Fast CDR pads its messages to 8 bytes
with bytes it leaves uninitialised; decoders accept both forms.

Decoders check every length and offset and raise :class:`CdrError` on anything that is
not a well-formed message of the type (a foreign writer can publish raw bytes).
"""
from __future__ import annotations

from collections.abc import Sequence
import struct
from typing import NamedTuple

from twolink_core.errors import InputError

#: CDR, little endian, no options: what every rmw_fastrtps message starts with.
ENCAPSULATION = b'\x00\x01\x00\x00'
_ORIGIN = 4                          # alignment is relative to the byte after the header
NS_PER_S = 1_000_000_000
_U32 = struct.Struct('<I')
_STAMP = struct.Struct('<iI')
_F64 = struct.Struct('<d')


class CdrError(InputError):
    """Bytes that are not a well-formed message of the expected type."""


class JointStateData(NamedTuple):
    """A sensor_msgs/JointState as plain values (stamp in integer nanoseconds). A named
    tuple: every loop node makes one per message, and a frozen dataclass took three
    times as long to build (1.2 against 0.4 us)."""

    stamp_ns: int
    frame_id: str
    name: tuple[str, ...]
    position: tuple[float, ...]
    velocity: tuple[float, ...]
    effort: tuple[float, ...]


class _Reader:
    __slots__ = ('buf', 'off')

    def __init__(self, buf: bytes) -> None:
        if len(buf) < _ORIGIN or bytes(buf[:2]) != ENCAPSULATION[:2]:
            raise CdrError('not little-endian CDR (bad encapsulation header)')
        self.buf = buf
        self.off = _ORIGIN

    def align(self, n: int) -> None:
        self.off += (-(self.off - _ORIGIN)) % n

    def need(self, n: int) -> None:
        if self.off + n > len(self.buf):
            raise CdrError(f'truncated at byte {self.off} ({len(self.buf)} bytes)')

    def u32(self) -> int:
        self.align(4)
        self.need(4)
        (value,) = _U32.unpack_from(self.buf, self.off)
        self.off += 4
        return value

    def stamp_ns(self) -> int:
        self.align(4)
        self.need(8)
        sec, nsec = _STAMP.unpack_from(self.buf, self.off)
        self.off += 8
        if nsec >= NS_PER_S:
            raise CdrError(f'nanosec {nsec} out of range')
        return sec * NS_PER_S + nsec

    def string(self) -> str:
        size = self.u32()
        if size == 0:
            return ''
        self.need(size)
        raw = bytes(self.buf[self.off:self.off + size])
        self.off += size
        if raw[-1:] != b'\x00':
            raise CdrError('string without its terminating NUL')
        try:
            return raw[:-1].decode('utf-8')
        except UnicodeDecodeError:
            raise CdrError('string is not UTF-8') from None

    def count(self, item_size: int) -> int:
        n = self.u32()
        if n * item_size > len(self.buf) - self.off:
            raise CdrError(f'sequence of {n} items longer than the message')
        return n

    def doubles(self) -> tuple[float, ...]:
        n = self.count(8)
        if not n:
            return ()
        self.align(8)
        self.need(8 * n)
        values = struct.unpack_from(f'<{n}d', self.buf, self.off)
        self.off += 8 * n
        return values

    def f64(self) -> float:
        self.align(8)
        self.need(8)
        (value,) = _F64.unpack_from(self.buf, self.off)
        self.off += 8
        return value


class _Writer:
    __slots__ = ('parts', 'size')

    def __init__(self) -> None:
        self.parts = [ENCAPSULATION]
        self.size = _ORIGIN

    def _pad(self, n: int) -> None:
        pad = (-(self.size - _ORIGIN)) % n
        if pad:
            self.parts.append(b'\x00' * pad)
            self.size += pad

    def raw(self, data: bytes, align: int = 1) -> None:
        self._pad(align)
        self.parts.append(data)
        self.size += len(data)

    def u32(self, value: int) -> None:
        self.raw(_U32.pack(value), 4)

    def string(self, text: str) -> None:
        data = text.encode('utf-8') + b'\x00'
        self.u32(len(data))
        self.raw(data)

    def doubles(self, values: Sequence[float]) -> None:
        self.u32(len(values))
        if values:
            self.raw(struct.pack(f'<{len(values)}d', *values), 8)

    def bytes(self) -> bytes:
        return b''.join(self.parts)   # minimal: no padding after the last field


def header_stamp_ns(raw: bytes) -> int:
    """Stamp [ns] of any message that starts with std_msgs/Header, or of a
    rosgraph_msgs/Clock (both begin with builtin_interfaces/Time)."""
    if len(raw) < _ORIGIN + 8:
        raise CdrError(f'{len(raw)} bytes: too short for a stamp')
    sec, nsec = _STAMP.unpack_from(raw, _ORIGIN)
    return sec * NS_PER_S + nsec


def decode_joint_state(raw: bytes) -> JointStateData:
    """A sensor_msgs/JointState from its CDR bytes."""
    r = _Reader(raw)
    stamp = r.stamp_ns()
    frame_id = r.string()
    names = tuple(r.string() for _ in range(r.count(5)))
    return JointStateData(stamp, frame_id, names, r.doubles(), r.doubles(), r.doubles())


#: Byte offset of the stamp in a message that begins with a Header or a Time.
STAMP_OFFSET = _ORIGIN
#: Byte offset of the value of a std_msgs/Float64.
FLOAT64_OFFSET = _ORIGIN


def joint_state_layout(raw: bytes) -> tuple[tuple[str, ...], dict[str, tuple[int, int]]]:
    """Names and, per array field, (byte offset, count) of one JointState: every message
    of a topic with the same bytes up to the first array shares them (the bag reader
    slices whole topics this way)."""
    r = _Reader(raw)
    r.stamp_ns()
    r.string()
    names = tuple(r.string() for _ in range(r.count(5)))
    arrays = {}
    for name in ('position', 'velocity', 'effort'):
        n = r.count(8)
        if n:
            r.align(8)
        arrays[name] = (r.off, n)
        r.need(8 * n)
        r.off += 8 * n
    return names, arrays


def float64_multiarray_layout(raw: bytes) -> tuple[int, int]:
    """(byte offset, count) of the data of one std_msgs/Float64MultiArray; messages with
    the same bytes before the data share them."""
    r = _Reader(raw)
    for _ in range(r.count(12)):
        r.string()
        r.u32()
        r.u32()
    r.u32()
    n = r.count(8)
    if n:
        r.align(8)
    r.need(8 * n)
    return r.off, n


# The two functions below find where a message's last field ends from its lengths alone,
# written out for speed (a recorder runs them on every message: 1 us a JointState here,
# against 6 us for a reader's generic walk). Offsets count from the buffer's start; the
# encapsulation header is 4 bytes, so 4-byte alignment relative to the origin is plain
# 4-byte alignment, and 8-byte alignment of offset o is ((o + 3) & -8) + 4.

def _message_end(raw, least: int, walk) -> int:
    """``walk(raw, len(raw))``, the end of a message's last field, checked: CdrError for
    a bad header, or bytes shorter than their lengths say."""
    end = len(raw)
    if end < least or bytes(raw[:2]) != ENCAPSULATION[:2]:
        raise CdrError('not little-endian CDR (bad encapsulation header)')
    try:
        off = walk(raw, end)
    except struct.error:
        raise CdrError(f'truncated ({end} bytes)') from None
    if off > end:
        raise CdrError(f'truncated: the message says {off} bytes, has {end}')
    return off


def _walk_joint_state(raw, end: int, counts: list | None = None) -> int:
    """The end of a JointState's last field; ``counts`` (if given) gets the offsets of
    its three array counts."""
    unpack = _U32.unpack_from
    off = (_ORIGIN + 12 + unpack(raw, _ORIGIN + 8)[0] + 3) & -4       # stamp, frame_id
    names = unpack(raw, off)[0]
    off += 4
    if 4 * names > end - off:
        raise CdrError(f'sequence of {names} names longer than the message')
    for _ in range(names):
        off = (off + 7 + unpack(raw, off)[0]) & -4
    for _ in range(3):                                         # position, velocity, effort
        if counts is not None:
            counts.append(off)
        n = unpack(raw, off)[0]
        off = ((off + 7) & -8) + 4 + 8 * n if n else off + 4
    return off


def _walk_float64_multiarray(raw, end: int) -> int:
    unpack = _U32.unpack_from
    dims = unpack(raw, _ORIGIN)[0]
    off = _ORIGIN + 4
    if 12 * dims > end - off:
        raise CdrError(f'sequence of {dims} dimensions longer than the message')
    for _ in range(dims):                                      # label, size, stride
        off = ((off + 7 + unpack(raw, off)[0]) & -4) + 8
    off += 4                                                   # data_offset
    n = unpack(raw, off)[0]
    return ((off + 7) & -8) + 4 + 8 * n if n else off + 4


def joint_state_end(raw) -> int:
    """Where a sensor_msgs/JointState's last field ends (bytes from the start, header
    included): what its minimal encoding keeps. CdrError if the bytes are shorter than
    their lengths say."""
    return _message_end(raw, _ORIGIN + 12, _walk_joint_state)


class JointStateEnds:
    """:func:`joint_state_end` for a stream of JointStates that remembers the layout of
    the last one: a message of the same length whose header, frame id, names and array
    counts (every byte the walk reads) are the last one's bytes ends where it did, found
    without the walk (a recorder takes a thousand a second of one layout: the walk was a
    twentieth of a recorded lockstep step)."""

    def __init__(self) -> None:
        self._length = -1
        self._head = b''                   # encapsulation header
        self._names = b''                  # frame id .. the position count, included
        self._names_end = 0
        self._velocity_at = self._effort_at = 0
        self._velocity = self._effort = b''
        self._end = 0

    def __call__(self, raw) -> int:
        if len(raw) == self._length and raw[:4] == self._head \
                and raw[_ORIGIN + 8:self._names_end] == self._names \
                and raw[self._velocity_at:self._velocity_at + 4] == self._velocity \
                and raw[self._effort_at:self._effort_at + 4] == self._effort:
            return self._end
        counts: list[int] = []
        end = _message_end(raw, _ORIGIN + 12,
                           lambda data, size: _walk_joint_state(data, size, counts))
        position_at, velocity_at, effort_at = counts
        self._length, self._end = len(raw), end
        self._head = bytes(raw[:4])
        self._names_end = position_at + 4
        self._names = bytes(raw[_ORIGIN + 8:self._names_end])
        self._velocity_at, self._effort_at = velocity_at, effort_at
        self._velocity = bytes(raw[velocity_at:velocity_at + 4])
        self._effort = bytes(raw[effort_at:effort_at + 4])
        return end


def float64_multiarray_end(raw) -> int:
    """Where a std_msgs/Float64MultiArray's last field ends (as :func:`joint_state_end`)."""
    return _message_end(raw, _ORIGIN + 4, _walk_float64_multiarray)


def encode_joint_state(stamp_ns: int, name: Sequence[str], position: Sequence[float],
                       velocity: Sequence[float] = (), effort: Sequence[float] = (),
                       frame_id: str = '') -> bytes:
    """CDR bytes of a sensor_msgs/JointState (see :class:`JointStateCodec` for the fast,
    fixed-names form the nodes use)."""
    w = _Writer()
    sec, nsec = divmod(int(stamp_ns), NS_PER_S)
    w.raw(_STAMP.pack(sec, nsec), 4)
    w.string(frame_id)
    w.u32(len(name))
    for item in name:
        w.string(item)
    for values in (position, velocity, effort):
        w.doubles([float(v) for v in values])
    return w.bytes()


class JointStateCodec:
    """Fast encoding and decoding of JointStates with fixed names and frame id (one
    ``struct`` call per message): what the nodes publish and take at the loop rate.
    A message with other names, frame id or array lengths is decoded the general way."""

    def __init__(self, name: Sequence[str], frame_id: str = '') -> None:
        self.name = tuple(name)
        self.frame_id = frame_id
        n = len(self.name)
        # the bytes between the stamp and the first sequence never change
        w = _Writer()
        w.raw(b'\x00' * 8, 4)
        w.string(frame_id)
        w.u32(n)
        for item in self.name:
            w.string(item)
        self._prefix = b''.join(w.parts)[_ORIGIN + 8:]
        self._layouts: dict[tuple[int, int, int], struct.Struct] = {}
        self._base = w.size

    def _layout(self, counts: tuple[int, int, int]) -> struct.Struct:
        fmt = ['<4siI', f'{len(self._prefix)}s']
        size = self._base
        for count in counts:
            pad = (-(size - _ORIGIN)) % 4
            fmt.append(f'{pad}x' if pad else '')
            size += pad
            fmt.append('I')
            size += 4
            if count:
                pad = (-(size - _ORIGIN)) % 8
                fmt.append(f'{pad}x' if pad else '')
                size += pad
                fmt.append(f'{count}d')
                size += 8 * count
        layout = struct.Struct(''.join(fmt))          # minimal: nothing after the last field
        self._layouts[counts] = layout
        return layout

    def encode(self, stamp_ns: int, position: Sequence[float],
               velocity: Sequence[float] = (), effort: Sequence[float] = ()) -> bytes:
        """CDR bytes of the JointState with these values."""
        counts = (len(position), len(velocity), len(effort))
        layout = self._layouts.get(counts) or self._layout(counts)
        sec, nsec = divmod(int(stamp_ns), NS_PER_S)
        return layout.pack(ENCAPSULATION, sec, nsec, self._prefix,
                           counts[0], *position, counts[1], *velocity, counts[2], *effort)

    def decode(self, raw: bytes) -> JointStateData:
        """The JointState in ``raw``; fast when it has this codec's names and frame id."""
        n = len(self.name)
        start = _ORIGIN + 8
        if raw[start:start + len(self._prefix)] == self._prefix and \
                bytes(raw[:2]) == ENCAPSULATION[:2]:
            for counts in ((n, n, n), (n, n, 0), (n, 0, 0)):
                layout = self._layouts.get(counts) or self._layout(counts)
                if len(raw) >= layout.size:
                    fields = layout.unpack_from(raw)
                    if fields[4:5] == (counts[0],) and \
                            fields[5 + n:6 + n] == (counts[1],) and \
                            fields[6 + n + counts[1]:7 + n + counts[1]] == (counts[2],):
                        sec, nsec = fields[1], fields[2]
                        if nsec >= NS_PER_S:
                            raise CdrError(f'nanosec {nsec} out of range')
                        p = 5
                        position = fields[p:p + n]
                        p += n + 1
                        velocity = fields[p:p + counts[1]]
                        p += counts[1] + 1
                        return JointStateData(sec * NS_PER_S + nsec, self.frame_id, self.name,
                                              position, velocity, fields[p:p + counts[2]])
        return decode_joint_state(raw)


_FLOAT64 = struct.Struct('<4sd')             # the double starts right after the header


def encode_float64(value: float) -> bytes:
    """CDR bytes of a std_msgs/Float64."""
    return _FLOAT64.pack(ENCAPSULATION, value)


def decode_float64(raw: bytes) -> float:
    """The value of a std_msgs/Float64."""
    if len(raw) < _FLOAT64.size or bytes(raw[:2]) != ENCAPSULATION[:2]:
        raise CdrError(f'{len(raw)} bytes: not a std_msgs/Float64')
    return _FLOAT64.unpack_from(raw)[1]


def encode_clock(stamp_ns: int) -> bytes:
    """CDR bytes of a rosgraph_msgs/Clock."""
    sec, nsec = divmod(int(stamp_ns), NS_PER_S)
    return ENCAPSULATION + _STAMP.pack(sec, nsec)


def decode_clock(raw: bytes) -> int:
    """The time [ns] of a rosgraph_msgs/Clock."""
    if len(raw) < _ORIGIN + 8:
        raise CdrError(f'{len(raw)} bytes: not a rosgraph_msgs/Clock')
    r = _Reader(raw)
    return r.stamp_ns()


class Float64MultiArrayEncoder:
    """Fast encoder for std_msgs/Float64MultiArray with a fixed layout (dimensions and
    data offset) and a fixed number of values."""

    def __init__(self, dims: Sequence[tuple[str, int, int]], count: int,
                 data_offset: int = 0) -> None:
        w = _Writer()
        w.u32(len(dims))
        for label, size, stride in dims:
            w.string(label)
            w.u32(size)
            w.u32(stride)
        w.u32(data_offset)
        w.u32(count)
        if count:
            w._pad(8)                 # the doubles' alignment (none after an empty one)
        self._prefix = b''.join(w.parts)
        self.count = count
        self._data = struct.Struct(f'<{count}d')

    def encode(self, values: Sequence[float]) -> bytes:
        """CDR bytes of the array with these values."""
        return self._prefix + self._data.pack(*values)


def decode_float64_multiarray(raw: bytes) -> tuple[list[tuple[str, int, int]], int,
                                                   tuple[float, ...]]:
    """(dims as (label, size, stride), data offset, data) of a std_msgs/Float64MultiArray."""
    r = _Reader(raw)
    dims = []
    for _ in range(r.count(12)):
        label = r.string()
        dims.append((label, r.u32(), r.u32()))
    offset = r.u32()
    return dims, offset, r.doubles()

