"""The firmware's portable C core (``firmware/core``) built for the host and loaded with
ctypes: the virtual MCU runs the code that gets flashed, and the tests compare its frames
with the Python codec's and its control law with the kernel's. The same core
cross-compiled for a Cortex-M3 runs in QEMU (:func:`run_in_qemu`).

The library is built on first use with the host's C compiler (``make -C firmware host``)
into ``firmware/build/host``; ``TWOLINK_FIRMWARE_DIR`` points elsewhere.
"""
from __future__ import annotations

import ctypes
import os
from pathlib import Path
import shutil
import struct
import subprocess

from twolink_core.control.controller import model_row
from twolink_core.errors import InputError
from twolink_core.loop import kernel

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
    _make(root, 'build/host/libtwolink_fw.so', 'host')
    return root / 'build' / 'host' / 'libtwolink_fw.so'


def make(target: str) -> subprocess.CompletedProcess:
    """``make -s target`` in the firmware tree (its output captured), one process at a
    time: two processes making the same tree at once (the suite's workers, each building
    on first use) write the same files, and one ran QEMU on an ELF the other was still
    linking (found: a lockup at reset, every register 0, beside a busy core). A file lock
    (fcntl) holds the others until the first is done; they then find it up to date."""
    import fcntl
    root = firmware_dir()
    (root / 'build').mkdir(exist_ok=True)
    with open(root / 'build' / '.make.lock', 'w') as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        return subprocess.run(['make', '-s', '-C', str(root), target], capture_output=True,
                              text=True, check=False)


def _make(root: Path, target: str, what: str) -> None:
    done = make(target)
    if done.returncode != 0:
        raise FirmwareBuildError(f'make -C {root} {what} failed:\n{done.stderr.strip()}')


class DeviceConfig(ctypes.Structure):
    """``tl_device_config`` (the first member of ``tl_device``)."""
    _fields_ = [('stream_rate_hz', ctypes.c_uint16), ('watchdog_ms', ctypes.c_uint16),
                ('protocol_version', ctypes.c_uint8),
                ('firmware_id', ctypes.c_char * FIRMWARE_ID_SIZE)]


class Ref(ctypes.Structure):
    """``tl_ref``: a reference point of the device loop at device time ``t_us``."""
    _fields_ = [('t_us', ctypes.c_uint32), ('q', ctypes.c_double * 2),
                ('qd', ctypes.c_double * 2), ('qdd', ctypes.c_double * 2)]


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
        'tl_device_rx_bytes': (None, [ctypes.c_void_p, ctypes.c_char_p, ctypes.c_size_t,
                                      ctypes.c_uint32]),
        'tl_device_set_encoder': (None, [ctypes.c_void_p, ctypes.c_int, ctypes.c_uint8]),
        'tl_device_set_estop': (None, [ctypes.c_void_p, ctypes.c_bool]),
        'tl_device_tick': (None, [ctypes.c_void_p, ctypes.c_uint32]),
        'tl_device_take_tx': (ctypes.c_uint16, [ctypes.c_void_p, u8p, ctypes.c_uint16]),
        'tl_device_count': (ctypes.c_int32, [ctypes.c_void_p, ctypes.c_int]),
        'tl_device_pwm': (ctypes.c_int16, [ctypes.c_void_p, ctypes.c_int]),
        'tl_device_status': (ctypes.c_uint16, [ctypes.c_void_p]),
        'tl_device_frames_ok': (ctypes.c_uint32, [ctypes.c_void_p]),
        'tl_ref_between': (None, [ctypes.POINTER(Ref), ctypes.POINTER(Ref), ctypes.c_uint32,
                                  ctypes.POINTER(Ref)]),
    }
    for name, (restype, argtypes) in sigs.items():
        fn = getattr(lib, name)
        fn.restype, fn.argtypes = restype, argtypes
    _LIB = lib
    return lib


def c_ref_between(a: tuple, b: tuple, now_us: int) -> tuple:
    """The device loop's reference at ``now_us`` between points ``a`` and ``b``, each
    (t_us, q, qd, qdd) with 2-tuples: (q, qd, qdd) as the firmware computes it."""
    def ref(point):
        t_us, q, qd, qdd = point
        return Ref(t_us & 0xFFFFFFFF, (ctypes.c_double * 2)(*q),
                   (ctypes.c_double * 2)(*qd), (ctypes.c_double * 2)(*qdd))
    out = Ref()
    library().tl_ref_between(ctypes.byref(ref(a)), ctypes.byref(ref(b)),
                             now_us & 0xFFFFFFFF, ctypes.byref(out))
    return tuple(out.q), tuple(out.qd), tuple(out.qdd)


def c_frame_encode(version: int, msg_type: int, sequence: int, payload: bytes) -> bytes:
    """The C codec's frame for a packed payload (tests compare it with the Python one)."""
    lib = library()
    out = (ctypes.c_uint8 * 256)()
    n = lib.tl_frame_encode(version, msg_type, sequence, payload, out, len(out))
    return bytes(out[:n])


def c_frame_decode(frame: bytes) -> tuple[int, tuple[int, int, int], bytes]:
    """(error code, (version, type, sequence), payload) from the C codec."""
    lib = library()
    header = (ctypes.c_uint8 * 4)()
    payload = (ctypes.c_uint8 * 128)()        # TL_MAX_PAYLOAD and more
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
        """The bytes a read brought, in one call (the firmware's FIFO path)."""
        self._lib.tl_device_rx_bytes(self._buf, bytes(data), len(data), now_us & 0xFFFFFFFF)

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


# -- the control law on the device (firmware/core/tl_control.c) ---------------------------

def _doubles(n: int):
    return ctypes.c_double * n


class ControlConfig(ctypes.Structure):
    """``tl_control_config``: the controller's rows, as :mod:`twolink_core.loop.kernel` builds
    them (control_row, model_row (the controller's model), gain_row, the curves' rows)."""
    _fields_ = [('ctrl', _doubles(len(kernel.CONTROL_FIELDS))),
                ('model', _doubles(len(kernel.PLANT_FIELDS))),
                ('gains', _doubles(len(kernel.GAIN_FIELDS)) * 2),
                ('comp', _doubles(len(kernel.STRIBECK_FIELDS)) * 2)]

    @classmethod
    def of(cls, config, robot) -> ControlConfig:
        """The rows of a :class:`~twolink_core.control.controller.ControllerConfig` with the
        controller's :class:`~twolink_core.model.params.RobotParams`, as ArmController uses
        them."""
        k = cls()
        k.set_rows(control_rows(config, robot))
        return k

    def set_rows(self, rows) -> None:
        ctrl, model, g1, g2, c1, c2 = rows
        self.ctrl[:] = ctrl
        self.model[:] = model
        self.gains[0][:], self.gains[1][:] = g1, g2
        self.comp[0][:], self.comp[1][:] = c1, c2


#: ``tl_control_output``'s fields, two doubles each (ControlOutput's, and pwm in counts)
CONTROL_OUTPUT_FIELDS = ('pwm', 'voltage', 'p', 'i', 'd', 'friction', 'feedforward', 'error')


class _JointCommand(ctypes.Structure):
    """``tl_joint_command``, in kernel.control_joint's order."""
    _fields_ = [(name, ctypes.c_double) for name in (
        'pwm_counts', 'volts', 'p', 'i_term', 'd', 'friction', 'error', 'u_pid', 'unsat')]


class _ControlOutput(ctypes.Structure):
    _fields_ = [(name, _doubles(2)) for name in CONTROL_OUTPUT_FIELDS]


class _Controller(ctypes.Structure):
    _fields_ = [('config', ControlConfig), ('i_term', _doubles(2)), ('has_output', ctypes.c_int),
                ('last', _ControlOutput)]


def control_rows(config, robot) -> tuple:
    """(ctrl, model, gains1, gains2, comp1, comp2): the rows the device's controller takes,
    the ones :class:`~twolink_core.control.controller.ArmController` builds."""
    return (kernel.control_row(config, robot), model_row(config, robot),
            kernel.gain_row(config.joint1), kernel.gain_row(config.joint2),
            config.compensator.joint1.row, config.compensator.joint2.row)


def _control_library() -> ctypes.CDLL:
    lib = library()
    if not hasattr(lib, '_tl_control_ready'):
        c = ctypes.c_double
        cp = ctypes.POINTER(ctypes.c_double)
        sigs = {
            'tl_control_joint': (None, [cp, cp, cp, c, c, c, c, c, c, c,
                                        ctypes.POINTER(_JointCommand)]),
            'tl_feedforward_volts': (None, [cp, cp, c, c, c, c, c, c, cp, cp]),
            'tl_pwm_duty': (c, [c, c]),
            'tl_controller_size': (ctypes.c_ulong, []),
            'tl_controller_init': (None, [ctypes.c_void_p, ctypes.POINTER(ControlConfig)]),
            'tl_controller_reset': (None, [ctypes.c_void_p]),
            'tl_controller_set_config': (None, [ctypes.c_void_p,
                                                ctypes.POINTER(ControlConfig)]),
            'tl_controller_update': (ctypes.POINTER(_ControlOutput),
                                     [ctypes.c_void_p, cp, cp, cp, cp, cp, c]),
        }
        for name, (restype, argtypes) in sigs.items():
            fn = getattr(lib, name)
            fn.restype, fn.argtypes = restype, argtypes
        if lib.tl_controller_size() != ctypes.sizeof(_Controller):
            raise FirmwareBuildError(f'tl_controller is {lib.tl_controller_size()} bytes, '
                                     f'its binding {ctypes.sizeof(_Controller)}: '
                                     'firmware.py and tl_control.h disagree')
        lib._tl_control_ready = True
    return lib


def c_control_joint(ctrl, gains, comp, i_term, dt, q_d, qd_d, q_meas, qd_meas,
                    ff_volts) -> tuple:
    """``tl_control_joint`` on the rows: the tuple :func:`twolink_core.loop.kernel.control_joint`
    returns."""
    lib = _control_library()
    out = _JointCommand()
    lib.tl_control_joint(_doubles(len(ctrl))(*ctrl), _doubles(len(gains))(*gains),
                         _doubles(len(comp))(*comp), i_term, dt, q_d, qd_d, q_meas, qd_meas,
                         ff_volts, ctypes.byref(out))
    return tuple(getattr(out, name) for name, _ in _JointCommand._fields_)


def c_feedforward_volts(ctrl, model, q1, q2, qd1, qd2, qdd1, qdd2) -> tuple[float, float]:
    """``tl_feedforward_volts``: :func:`twolink_core.loop.kernel.feedforward_volts` in C."""
    lib = _control_library()
    ff1, ff2 = ctypes.c_double(), ctypes.c_double()
    lib.tl_feedforward_volts(_doubles(len(ctrl))(*ctrl), _doubles(len(model))(*model), q1, q2,
                             qd1, qd2, qdd1, qdd2, ctypes.byref(ff1), ctypes.byref(ff2))
    return ff1.value, ff2.value


def c_pwm_duty(pwm_counts: float, limit: float) -> float:
    """``tl_pwm_duty``: :func:`twolink_core.loop.kernel.pwm_duty` in C (the duty the device
    drives)."""
    return _control_library().tl_pwm_duty(pwm_counts, limit)


class DeviceController:
    """The firmware's two-joint controller (``tl_controller``), built for the host: the
    same calls as :class:`~twolink_core.control.controller.ArmController` (update, reset,
    set_config), its output a dict {field: (joint1, joint2)} of
    :data:`CONTROL_OUTPUT_FIELDS`."""

    def __init__(self, config, robot) -> None:
        self._lib = _control_library()
        self.robot = robot
        self._state = _Controller()
        self._lib.tl_controller_init(ctypes.byref(self._state),
                                     ctypes.byref(ControlConfig.of(config, robot)))

    def set_config(self, config) -> None:
        self._lib.tl_controller_set_config(ctypes.byref(self._state),
                                           ctypes.byref(ControlConfig.of(config, self.robot)))

    def reset(self) -> None:
        self._lib.tl_controller_reset(ctypes.byref(self._state))

    @property
    def i_term(self) -> tuple[float, float]:
        return tuple(self._state.i_term)

    def update(self, q_d, qd_d, qdd_d, q_meas, qd_meas, dt_s: float) -> dict:
        pair = _doubles(2)
        out = self._lib.tl_controller_update(ctypes.byref(self._state), pair(*q_d),
                                             pair(*qd_d), pair(*qdd_d), pair(*q_meas),
                                             pair(*qd_meas), dt_s).contents
        return {name: tuple(getattr(out, name)) for name in CONTROL_OUTPUT_FIELDS}


# -- vector files for the control law's test programs (firmware/test/control_vectors.c) ----

def double_hex(x: float) -> str:
    """The 16 hex digits of a double's IEEE-754 bits (exact, and read by strtoull)."""
    return struct.pack('>d', x).hex()


def hex_double(text: str) -> float:
    return struct.unpack('>d', bytes.fromhex(text))[0]


def control_vector_line(kind: str, values=()) -> str:
    """One record of a control_vectors file: ``config``/``set`` with the rows of
    :func:`control_rows`, ``sample`` with (q_d, qd_d, qdd_d, q_meas, qd_meas, dt), or
    ``reset``."""
    flat = []
    for v in values:
        flat.extend(v) if isinstance(v, (tuple, list)) else flat.append(v)
    return ' '.join([kind] + [double_hex(float(x)) for x in flat]) + '\n'


def parse_control_outputs(text: str) -> list[dict]:
    """The ``out`` lines of control_vectors, each {field: (joint1, joint2)}."""
    rows = []
    for line in text.splitlines():
        if not line.startswith('out '):
            continue
        values = [hex_double(h) for h in line.split()[1:]]
        rows.append({name: (values[2 * i], values[2 * i + 1])
                     for i, name in enumerate(CONTROL_OUTPUT_FIELDS)})
    return rows


# -- QEMU: the core on an emulated Cortex-M3 (firmware/mps2_an385) ---------------------------

def build_qemu_programs() -> Path:
    """Cross-compile the semihosted test programs for mps2-an385 (``make qemu``); returns
    their directory."""
    root = firmware_dir()
    if shutil.which('arm-none-eabi-gcc') is None:
        raise FirmwareBuildError('the Cortex-M3 build needs arm-none-eabi-gcc '
                                 '(scripts/setup.sh installs it)')
    _make(root, 'qemu', 'qemu')
    return root / 'build' / 'mps2_an385'


def build_board_firmware() -> Path:
    """Cross-compile the firmware's graph port for mps2-an385 (``make mps2``: the tick
    and the host protocol through a mailbox in PSRAM, a doorbell on UART1); returns the
    ELF."""
    root = firmware_dir()
    if shutil.which('arm-none-eabi-gcc') is None:
        raise FirmwareBuildError('the Cortex-M3 build needs arm-none-eabi-gcc '
                                 '(scripts/setup.sh installs it)')
    _make(root, 'build/mps2_an385/twolink.elf', 'mps2')
    return root / 'build' / 'mps2_an385' / 'twolink.elf'


def run_in_qemu(program: Path, args=(), icount: bool = False,
                timeout_s: float = 60.0) -> subprocess.CompletedProcess:
    """Run a semihosted program in ``qemu-system-arm -M mps2-an385``
    (``firmware/mps2_an385/run.sh``): its stdout, and its exit status as QEMU's.
    ``icount``: one instruction per virtual ns (SysTick then counts instructions)."""
    if shutil.which('qemu-system-arm') is None:
        raise FirmwareBuildError('running the Cortex-M3 build needs qemu-system-arm '
                                 '(scripts/setup.sh installs it)')
    argv = [str(firmware_dir() / 'mps2_an385' / 'run.sh')] + (['--icount'] if icount else [])
    proc = subprocess.Popen(argv + [str(program), *map(str, args)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        out, err = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()                                    # run.sh exec'd QEMU: its own pid
        out, err = proc.communicate()
        raise FirmwareBuildError(f'{program.name} did not end in QEMU within '
                                 f'{timeout_s:g} s:\n{err.strip()}') from None
    return subprocess.CompletedProcess(argv, proc.returncode, out, err)
