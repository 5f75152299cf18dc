"""The device protocol (version 3) between the host and the arm's microcontroller.

The firmware's C core (``firmware/core/tl_protocol.h``) is the other implementation of
the same frames; :data:`SCHEMA` is the text both sides hash into the handshake's schema
hash, and golden frames are tested byte for byte against the C codec. A frame is
``COBS(header + payload + CRC-16/CCITT-FALSE) + 0x00``; the header is {protocol version
u8, message type u8, sequence u16}; payloads are fixed-size little-endian. Any garbage
resynchronises at the next 0x00. Version 2 adds the loop on the device (CONFIG rows,
LOCATION, REF points, TERMS); version 3 (the same layouts) has the device interpolate
between the REF points it holds (a host relying on it must not meet a version-2 device,
which holds each point); another version is refused in the handshake. See
``docs/protocol.md``.
"""
from __future__ import annotations

import binascii
from dataclasses import dataclass
import enum
import struct

from cobs import cobs

from twolink_core.errors import InputError

PROTOCOL_VERSION = 3
HEADER = struct.Struct('<BBH')
CRC = struct.Struct('<H')
DELIMITER = b'\x00'
FIRMWARE_ID_SIZE = 16
PWM_MAX = 255


class MsgType(enum.IntEnum):
    """Message types; HELLO, CMD, ENABLE, DISABLE, CLEAR_FAULT, CONFIG, LOCATION and REF go
    host -> device."""
    HELLO = 0x01
    HELLO_ACK = 0x02
    CMD = 0x10
    STATE = 0x11
    ENABLE = 0x20
    DISABLE = 0x21
    CLEAR_FAULT = 0x22
    TERMS = 0x12
    CONFIG = 0x30
    CONFIG_ACK = 0x31
    LOCATION = 0x32
    REF = 0x33


class Status(enum.IntFlag):
    """STATE status bits (latched until CLEAR_FAULT; DISARMED until ENABLE)."""
    WATCHDOG = 0x0001
    ESTOP = 0x0002
    DISARMED = 0x0004
    DEVICE = 0x0008          #: the device closes the loop (not latched)
    UNDERRUN = 0x0010        #: device loop: no reference point due, holding (not latched)


class Location(enum.IntEnum):
    """Who closes the loop (LOCATION)."""
    HOST = 0                 #: the host sends PWM in CMD, as in version 1
    DEVICE = 1               #: the device runs the control law on REF points


class Section(enum.IntEnum):
    """CONFIG sections: the kernel's rows (:mod:`twolink_core.loop.kernel`), nine values a
    message, unused ones 0."""
    CONTROL = 1              #: control_row
    MODEL = 2                #: plant_row of the controller's model (feedforward)
    GAINS = 3                #: gain_row of one joint
    CURVE = 4                #: the compensator curve row of one joint
    ENCODER = 5              #: rad_per_count, home counts 1 and 2, window samples, period s
    LOCATION = 16            #: in CONFIG_ACK: the answer to a LOCATION


class ConfigResult(enum.IntEnum):
    """CONFIG_ACK results."""
    OK = 0
    UNKNOWN = 1              #: no such section or joint
    INVALID = 2              #: a value not finite or out of its range
    INCOMPLETE = 3           #: LOCATION device before every section was set


class TermsFlags(enum.IntFlag):
    """TERMS flags."""
    UNDERRUN = 0x0001        #: this tick held the last reference
    NO_REFERENCE = 0x0002    #: no reference point yet: 0 output


CONFIG_VALUES = 9
#: TERMS pairs (joint 1, joint 2), in order
TERMS_PAIRS = ('voltage', 'p', 'i', 'd', 'friction', 'feedforward', 'error')


ENABLE_BOTH = 0x03

#: payload layouts (struct format, field names); the same order as the C structs
LAYOUTS: dict[MsgType, tuple[str, tuple[str, ...]]] = {
    MsgType.HELLO: ('<I', ('schema_hash',)),
    MsgType.HELLO_ACK: ('<IIHH16s', ('schema_hash', 'boot_id', 'stream_rate_hz',
                                     'watchdog_ms', 'firmware_id')),
    MsgType.CMD: ('<IhhB', ('host_time_us', 'pwm1', 'pwm2', 'enable')),
    MsgType.STATE: ('<IHiihhHH', ('mcu_time_us', 'last_cmd_sequence', 'counts1', 'counts2',
                                  'pwm1', 'pwm2', 'status', 'rx_errors')),
    MsgType.ENABLE: ('<', ()),
    MsgType.DISABLE: ('<', ()),
    MsgType.CLEAR_FAULT: ('<', ()),
    MsgType.TERMS: ('<IIH14d', ('mcu_time_us', 'ref_time_us', 'flags')
                    + tuple(f'{name}{j}' for name in TERMS_PAIRS for j in (1, 2))),
    MsgType.CONFIG: ('<BB9d', ('section', 'joint')
                     + tuple(f'v{k}' for k in range(1, CONFIG_VALUES + 1))),
    MsgType.CONFIG_ACK: ('<BBB', ('section', 'joint', 'result')),
    MsgType.LOCATION: ('<BH', ('location', 'watchdog_ms')),
    MsgType.REF: ('<I6d', ('t_us', 'q1', 'q2', 'qd1', 'qd2', 'qdd1', 'qdd2')),
}
_STRUCTS = {t: struct.Struct(fmt) for t, (fmt, _) in LAYOUTS.items()}
_SCHEMA_CODES = {'I': 'u32', 'H': 'u16', 'i': 'i32', 'h': 'i16', 'B': 'u8', '16s': 'c16',
                 'd': 'f64'}


def _schema_text() -> str:
    import re
    parts = [f'twolink-device/{PROTOCOL_VERSION}']
    for t, (fmt, _) in LAYOUTS.items():
        codes = []
        for count, code in re.findall(r'(\d*)([a-zA-Z])', fmt[1:]):
            if code == 's':
                codes.append(_SCHEMA_CODES[count + code])
            else:
                codes.append(_SCHEMA_CODES[code] + (f'*{count}' if count else ''))
        parts.append(f'{t.name}={t.value:02x}:{",".join(codes)}')
    return ';'.join(parts)


#: the layouts as text, identical to the firmware's TL_SCHEMA (tested)
SCHEMA = _schema_text()


def fnv1a_32(data: bytes) -> int:
    """FNV-1a, 32 bit (the firmware's tl_schema_hash)."""
    h = 2166136261
    for byte in data:
        h = ((h ^ byte) * 16777619) & 0xFFFFFFFF
    return h


SCHEMA_HASH = fnv1a_32(SCHEMA.encode())


class FrameError(InputError):
    """A frame that fails COBS, CRC, type or size checks (counted, never acted on)."""


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF): the stdlib's crc_hqx."""
    return binascii.crc_hqx(data, 0xFFFF)


@dataclass(frozen=True)
class Frame:
    """One decoded frame: header fields and the payload's named values."""
    version: int
    type: MsgType
    sequence: int
    fields: dict

    def __getattr__(self, name: str):
        try:
            return self.fields[name]
        except KeyError:
            raise AttributeError(name) from None


def encode(msg_type: MsgType, sequence: int, version: int = PROTOCOL_VERSION,
           **fields) -> bytes:
    """A complete frame, delimiter included, from the named payload values."""
    msg_type = MsgType(msg_type)
    _, names = LAYOUTS[msg_type]
    if set(fields) != set(names):
        raise ValueError(f'{msg_type.name} takes {names}, got {tuple(fields)}')
    payload = _STRUCTS[msg_type].pack(*(fields[n] for n in names))
    raw = HEADER.pack(version, msg_type, sequence & 0xFFFF) + payload
    return cobs.encode(raw + CRC.pack(crc16(raw))) + DELIMITER


def decode(frame: bytes) -> Frame:
    """One frame's bytes between delimiters (no 0x00) into a :class:`Frame`."""
    try:
        raw = cobs.decode(frame)
    except cobs.DecodeError as err:
        raise FrameError(f'COBS: {err}') from None
    if len(raw) < HEADER.size + CRC.size:
        raise FrameError(f'short frame ({len(raw)} bytes)')
    (crc,) = CRC.unpack_from(raw, len(raw) - CRC.size)
    if crc16(raw[:-CRC.size]) != crc:
        raise FrameError('CRC mismatch')
    version, type_code, sequence = HEADER.unpack_from(raw)
    try:
        msg_type = MsgType(type_code)
    except ValueError:
        raise FrameError(f'unknown message type 0x{type_code:02x}') from None
    layout = _STRUCTS[msg_type]
    payload = raw[HEADER.size:-CRC.size]
    if len(payload) != layout.size:
        raise FrameError(f'{msg_type.name} payload of {len(payload)} bytes, '
                         f'expected {layout.size}')
    return Frame(version, msg_type, sequence,
                 dict(zip(LAYOUTS[msg_type][1], layout.unpack(payload))))


class FrameReader:
    """Splits a byte stream at 0x00 and decodes each frame; bad frames are counted in
    :attr:`rejected` and skipped, so garbage costs at most the frame it hits."""

    MAX_FRAME = 160         # longer runs without a delimiter are garbage (TERMS: 130)

    def __init__(self) -> None:
        self._buffer = bytearray()
        self.rejected = 0
        self.accepted = 0
        self.last_error = ''

    def feed(self, data: bytes) -> list[Frame]:
        """Decoded frames completed by ``data``, in order."""
        frames = []
        self._buffer += data
        while True:
            end = self._buffer.find(0)
            if end < 0:
                if len(self._buffer) > self.MAX_FRAME:
                    self._buffer.clear()
                    self.rejected += 1
                    self.last_error = 'no delimiter'
                break
            chunk = bytes(self._buffer[:end])
            del self._buffer[:end + 1]
            if not chunk:
                continue
            try:
                frames.append(decode(chunk))
                self.accepted += 1
            except FrameError as err:
                self.rejected += 1
                self.last_error = str(err)
        return frames


def firmware_id_text(raw: bytes) -> str:
    """The HELLO_ACK firmware id as text (NUL padded)."""
    return raw.split(b'\x00', 1)[0].decode('ascii', 'replace')
