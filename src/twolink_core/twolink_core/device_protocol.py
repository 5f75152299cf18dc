"""The device protocol (version 1) between the host and the arm's microcontroller.

The firmware's C core (``firmware/core/tl_protocol.h``) is the other implementation of
the same frames; :data:`SCHEMA` is the text both sides hash into the handshake's schema
hash, and golden frames are tested byte for byte against the C codec. A frame is
``COBS(header + payload + CRC-16/CCITT-FALSE) + 0x00``; the header is {protocol version
u8, message type u8, sequence u16}; payloads are fixed-size little-endian. Any garbage
resynchronises at the next 0x00. See ``docs/protocol.md``.
"""
from __future__ import annotations

import binascii
from dataclasses import dataclass
import enum
import struct

from cobs import cobs

from twolink_core.errors import InputError

PROTOCOL_VERSION = 1
HEADER = struct.Struct('<BBH')
CRC = struct.Struct('<H')
DELIMITER = b'\x00'
FIRMWARE_ID_SIZE = 16
PWM_MAX = 255


class MsgType(enum.IntEnum):
    """Message types; HELLO, CMD, ENABLE, DISABLE, CLEAR_FAULT go host -> device."""
    HELLO = 0x01
    HELLO_ACK = 0x02
    CMD = 0x10
    STATE = 0x11
    ENABLE = 0x20
    DISABLE = 0x21
    CLEAR_FAULT = 0x22


class Status(enum.IntFlag):
    """STATE status bits (latched until CLEAR_FAULT; DISARMED until ENABLE)."""
    WATCHDOG = 0x0001
    ESTOP = 0x0002
    DISARMED = 0x0004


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
}
_STRUCTS = {t: struct.Struct(fmt) for t, (fmt, _) in LAYOUTS.items()}
_SCHEMA_CODES = {'I': 'u32', 'H': 'u16', 'i': 'i32', 'h': 'i16', 'B': 'u8', '16s': 'c16'}


def _schema_text() -> str:
    parts = [f'twolink-device/{PROTOCOL_VERSION}']
    for t, (fmt, _) in LAYOUTS.items():
        codes, rest = [], fmt[1:]
        while rest:
            token = '16s' if rest.startswith('16s') else rest[0]
            codes.append(_SCHEMA_CODES[token])
            rest = rest[len(token):]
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

    MAX_FRAME = 64          # longer runs without a delimiter are garbage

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
