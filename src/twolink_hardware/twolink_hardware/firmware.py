"""The firmware's portable C core (``firmware/core``) built for the host and loaded with
ctypes: the virtual MCU runs the code that gets flashed, and the tests compare its frames
with the Python codec's.

The library is built on first use with the host's C compiler (``make -C firmware host``)
into ``firmware/build/host``; ``TWOLINK_FIRMWARE_DIR`` points elsewhere.
"""
from __future__ import annotations

import ctypes
import os
from pathlib import Path
import shutil
import subprocess

from twolink_core.errors import InputError

FIRMWARE_ID_SIZE = 16


class FirmwareBuildError(InputError):
    """The firmware core could not be found or built for the host."""


def firmware_dir() -> Path:
    """``firmware/`` of this checkout (the package is installed as symlinks into it)."""
    env = os.environ.get('TWOLINK_FIRMWARE_DIR')
    if env:
        return Path(env)
    for parent in Path(__file__).resolve().parents:
        if (parent / 'firmware' / 'core' / 'tl_device.c').is_file():
            return parent / 'firmware'
    raise FirmwareBuildError('firmware/ not found beside the package; set '
                             'TWOLINK_FIRMWARE_DIR')


def build_host_library() -> Path:
    """Build (if out of date) and return ``libtwolink_fw.so``."""
    root = firmware_dir()
    if shutil.which('make') is None or shutil.which(os.environ.get('CC', 'cc')) is None:
        raise FirmwareBuildError('building the firmware core needs make and a C compiler')
    done = subprocess.run(['make', '-s', '-C', str(root), 'build/host/libtwolink_fw.so'],
                          capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise FirmwareBuildError(f'make -C {root} host failed:\n{done.stderr.strip()}')
    return root / 'build' / 'host' / 'libtwolink_fw.so'


class DeviceConfig(ctypes.Structure):
    """``tl_device_config`` (the first member of ``tl_device``)."""
    _fields_ = [('stream_rate_hz', ctypes.c_uint16), ('watchdog_ms', ctypes.c_uint16),
                ('protocol_version', ctypes.c_uint8),
                ('firmware_id', ctypes.c_char * FIRMWARE_ID_SIZE)]


_LIB: ctypes.CDLL | None = None


def library() -> ctypes.CDLL:
    """The loaded firmware core, its signatures declared."""
    global _LIB
    if _LIB is not None:
        return _LIB
    lib = ctypes.CDLL(str(build_host_library()))
    u8p = ctypes.POINTER(ctypes.c_uint8)
    sigs = {
        'tl_crc16': (ctypes.c_uint16, [ctypes.c_char_p, ctypes.c_size_t]),
        'tl_schema_hash': (ctypes.c_uint32, []),
        'tl_frame_encode': (ctypes.c_size_t, [ctypes.c_uint8, ctypes.c_uint8,
                                              ctypes.c_uint16, ctypes.c_char_p, u8p,
                                              ctypes.c_size_t]),
        'tl_frame_decode': (ctypes.c_int, [ctypes.c_char_p, ctypes.c_size_t, u8p, u8p]),
        'tl_device_size': (ctypes.c_size_t, []),
        'tl_device_default_config': (None, [ctypes.POINTER(DeviceConfig)]),
        'tl_device_init': (None, [ctypes.c_void_p, ctypes.POINTER(DeviceConfig),
                                  ctypes.c_uint32, ctypes.c_uint32]),
        'tl_device_rx_byte': (None, [ctypes.c_void_p, ctypes.c_uint8, ctypes.c_uint32]),
        'tl_device_set_encoder': (None, [ctypes.c_void_p, ctypes.c_int, ctypes.c_uint8]),
        'tl_device_set_estop': (None, [ctypes.c_void_p, ctypes.c_bool]),
        'tl_device_tick': (None, [ctypes.c_void_p, ctypes.c_uint32]),
        'tl_device_take_tx': (ctypes.c_uint16, [ctypes.c_void_p, u8p, ctypes.c_uint16]),
        'tl_device_count': (ctypes.c_int32, [ctypes.c_void_p, ctypes.c_int]),
        'tl_device_pwm': (ctypes.c_int16, [ctypes.c_void_p, ctypes.c_int]),
        'tl_device_status': (ctypes.c_uint16, [ctypes.c_void_p]),
        'tl_device_frames_ok': (ctypes.c_uint32, [ctypes.c_void_p]),
    }
    for name, (restype, argtypes) in sigs.items():
        fn = getattr(lib, name)
        fn.restype, fn.argtypes = restype, argtypes
    _LIB = lib
    return lib


def c_frame_encode(version: int, msg_type: int, sequence: int, payload: bytes) -> bytes:
    """The C codec's frame for a packed payload (tests compare it with the Python one)."""
    lib = library()
    out = (ctypes.c_uint8 * 64)()
    n = lib.tl_frame_encode(version, msg_type, sequence, payload, out, len(out))
    return bytes(out[:n])


def c_frame_decode(frame: bytes) -> tuple[int, tuple[int, int, int], bytes]:
    """(error code, (version, type, sequence), payload) from the C codec."""
    lib = library()
    header = (ctypes.c_uint8 * 4)()
    payload = (ctypes.c_uint8 * 32)()
    code = lib.tl_frame_decode(frame, len(frame), header, payload)
    h = bytes(header)
    return code, (h[0], h[1], h[2] | h[3] << 8), bytes(payload)


class FirmwareDevice:
    """One ``tl_device``: the firmware's state machine, driven by the caller's clock."""

    def __init__(self, boot_id: int, now_us: int, stream_rate_hz: int = 1000,
                 watchdog_ms: int = 50, protocol_version: int | None = None) -> None:
        self._lib = library()
        self._buf = ctypes.create_string_buffer(self._lib.tl_device_size())
        cfg = DeviceConfig()
        self._lib.tl_device_default_config(ctypes.byref(cfg))
        cfg.stream_rate_hz = stream_rate_hz
        cfg.watchdog_ms = watchdog_ms
        if protocol_version is not None:
            cfg.protocol_version = protocol_version
        self._lib.tl_device_init(self._buf, ctypes.byref(cfg), boot_id & 0xFFFFFFFF,
                                 now_us & 0xFFFFFFFF)
        self.boot_id = boot_id
        self._out = (ctypes.c_uint8 * 512)()

    @property
    def config(self) -> DeviceConfig:
        """The live configuration (writable: a test device can change its version)."""
        return DeviceConfig.from_buffer(self._buf)

    def receive(self, data: bytes, now_us: int) -> None:
        for byte in data:
            self._lib.tl_device_rx_byte(self._buf, byte, now_us & 0xFFFFFFFF)

    def set_encoder(self, joint: int, ab: int) -> None:
        self._lib.tl_device_set_encoder(self._buf, joint, ab)

    def set_estop(self, pressed: bool) -> None:
        self._lib.tl_device_set_estop(self._buf, pressed)

    def tick(self, now_us: int) -> None:
        self._lib.tl_device_tick(self._buf, now_us & 0xFFFFFFFF)

    def take_tx(self) -> bytes:
        n = self._lib.tl_device_take_tx(self._buf, self._out, len(self._out))
        return bytes(self._out[:n])

    def count(self, joint: int) -> int:
        return self._lib.tl_device_count(self._buf, joint)

    def pwm(self, joint: int) -> int:
        return self._lib.tl_device_pwm(self._buf, joint)

    @property
    def frames_ok(self) -> int:
        """Valid frames received since power-up."""
        return self._lib.tl_device_frames_ok(self._buf)

    @property
    def status(self) -> int:
        return self._lib.tl_device_status(self._buf)
