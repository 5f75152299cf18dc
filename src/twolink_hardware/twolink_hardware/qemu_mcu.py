"""The firmware on an emulated Cortex-M3 in front of the simulated plant: ``--hardware
qemu`` and ``python -m twolink_hardware.qemu_mcu``.

``qemu-system-arm -M mps2-an385`` runs the firmware's graph port
(``firmware/mps2_an385/main.c``, built by ``make -C firmware mps2``): the cross-compiled
core, soft-float, newlib's libm, its own SysTick at 1 kHz. Its UART0 carries the host
protocol on a pty (the device path printed first, a stable symlink to it), which the
serial driver bridge opens as it would the LPC1768's USB serial. Its UART1 is the plant
channel, a Unix socket this process serves: every firmware tick sends a BRIDGE frame
(both L298N channels' duty and direction pins), and this process answers with a PINS
frame after advancing the plant by that tick with the bridge's voltage: both encoders'
counts (from 0 at power-up, as the quadrature decoder counts) and the e-stop input. The
plant thus steps on the emulated MCU's clock, one tick at a time, however late this
process reads.

Faults from stdin, one per line: ``estop on|off``, ``quit`` (the virtual MCU's byte
faults, stall and unplug are not emulated here).
"""
from __future__ import annotations

import os
import random
import re
import select
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time

from twolink_core.loop import kernel
from twolink_core.model.motor import duty_to_voltage
from twolink_core.model.plant import Plant
from twolink_core.sim.simulation import Scenario
from twolink_hardware.firmware import FirmwareBuildError
from twolink_hardware.firmware import build_board_firmware
from twolink_hardware.mcu_sim import add_board_arguments
from twolink_hardware.mcu_sim import check_board_arguments
from twolink_hardware.mcu_sim import command_main
from twolink_hardware.mcu_sim import read_fault_commands
from twolink_hardware.mcu_sim import take_timer_priority

MACHINE = 'mps2-an385'
#: where the firmware's two strap words live (``power_up_words`` in main.c, board.ld)
STRAPS_ADDRESS = 0x20000000
#: the plant channel's frames (main.c): SYNC, type, payload, XOR of type and payload
SYNC = 0xA5
BRIDGE = ord('B')          # duty1 in1 in2 duty2 in1 in2
PINS = ord('E')            # count1 count2 (int32 little-endian), e-stop (0/1)
BRIDGE_PAYLOAD = 6
#: the firmware's tick (SysTick at 1 kHz)
TICK_S = 1e-3
_PTY_LINE = re.compile(rb'char device redirected to (\S+) \(label host\)')


def bridge_pwm(duty: int, in1: int, in2: int) -> int:
    """The signed duty an L298N channel drives: IN1 alone forward, IN2 alone backward,
    both alike no drive."""
    if in1 and not in2:
        return duty
    if in2 and not in1:
        return -duty
    return 0


class BridgeFrames:
    """The plant channel's receiver: bytes in, (pwm1, pwm2) per complete BRIDGE frame
    out; a frame with a wrong check byte is dropped and counted."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self.bad_frames = 0

    def feed(self, data: bytes) -> list[tuple[int, int]]:
        self._buf += data
        out = []
        size = 2 + BRIDGE_PAYLOAD + 1
        while True:
            start = self._buf.find(bytes((SYNC, BRIDGE)))
            if start < 0:
                del self._buf[:max(0, len(self._buf) - 1)]
                return out
            if len(self._buf) - start < size:
                del self._buf[:start]
                return out
            frame = self._buf[start:start + size]
            check = 0
            for byte in frame[1:-1]:
                check ^= byte
            if check != frame[-1]:
                self.bad_frames += 1
                del self._buf[:start + 1]
                continue
            d1, a1, b1, d2, a2, b2 = frame[2:2 + BRIDGE_PAYLOAD]
            out.append((bridge_pwm(d1, a1, b1), bridge_pwm(d2, a2, b2)))
            del self._buf[:start + size]


def pins_frame(count1: int, count2: int, estop: bool) -> bytes:
    """A PINS frame: both encoders' counts and the e-stop input."""
    payload = (count1 & 0xFFFFFFFF).to_bytes(4, 'little') + \
        (count2 & 0xFFFFFFFF).to_bytes(4, 'little') + bytes((1 if estop else 0,))
    check = PINS
    for byte in payload:
        check ^= byte
    return bytes((SYNC, PINS)) + payload + bytes((check,))


class QemuBoard:
    """QEMU with the firmware, the plant it drives, and the pty the host opens."""

    def __init__(self, scenario: Scenario, watchdog_ms: int = 0, estop: bool = False,
                 seed: int | None = None, link_path: str | None = None, log=None) -> None:
        self.log = log or (lambda text: print(f'qemu-mcu: {text}', file=sys.stderr,
                                              flush=True))
        robot = scenario.robot
        self.period_s = scenario.timing.plant_period_s
        self.steps_per_tick = max(1, round(TICK_S / self.period_s))
        self.plant = Plant(robot, self.period_s, scenario.plant.substeps,
                           scenario.plant.initial_position_rad)
        self.driver = robot.driver
        self.rad_per_count = robot.encoder.rad_per_count
        self.zero_counts = tuple(kernel.encoder_counts(q, self.rad_per_count)
                                 for q in self.plant.position)
        self.watchdog_ms = watchdog_ms
        self.estop = estop
        self.noise = random.Random(seed).getrandbits(32)
        self._dir = tempfile.mkdtemp(prefix='twolink-qemu-')
        self.link_path = link_path or os.path.join(self._dir, 'tty')
        self.frames = BridgeFrames()
        self.qemu: subprocess.Popen | None = None
        self.conn: socket.socket | None = None
        self.stats = {'ticks': 0, 'late_reads': 0, 'max_ticks_per_read': 0}

    def start(self, timeout_s: float = 30.0) -> str:
        """Build the firmware, start QEMU, accept its plant channel; return the device
        path (a symlink to QEMU's pty)."""
        elf = build_board_firmware()
        if shutil.which('qemu-system-arm') is None:
            raise FirmwareBuildError('--hardware qemu needs qemu-system-arm '
                                     '(scripts/setup.sh installs it)')
        sock_path = os.path.join(self._dir, 'plant.sock')
        server = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        server.bind(sock_path)
        server.listen(1)
        argv = ['qemu-system-arm', '-M', MACHINE, '-nographic', '-monitor', 'none',
                '-chardev', 'pty,id=host', '-chardev', f'socket,id=plant,path={sock_path}',
                '-serial', 'chardev:host', '-serial', 'chardev:plant', '-kernel', str(elf),
                '-device', f'loader,addr={STRAPS_ADDRESS:#x},data={self.noise:#x},'
                           'data-len=4',
                '-device', f'loader,addr={STRAPS_ADDRESS + 4:#x},data={self.watchdog_ms},'
                           'data-len=4']
        self.qemu = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT)
        deadline = time.monotonic() + timeout_s
        server.settimeout(timeout_s)
        try:
            self.conn, _ = server.accept()
        finally:
            server.close()
        out = b''
        while (match := _PTY_LINE.search(out)) is None:
            if time.monotonic() > deadline or self.qemu.poll() is not None:
                raise FirmwareBuildError(f'QEMU gave no host pty: {out.decode().strip()}')
            if select.select([self.qemu.stdout], [], [], 0.2)[0]:
                out += os.read(self.qemu.stdout.fileno(), 4096)
        pty = match.group(1).decode()
        tmp = f'{self.link_path}.new'
        os.symlink(pty, tmp)
        os.replace(tmp, self.link_path)
        self.log(f'QEMU {MACHINE} pid {self.qemu.pid}: host protocol on {pty}, '
                 f'boot noise {self.noise:08x}')
        return self.link_path

    def counts(self) -> tuple[int, int]:
        return tuple(kernel.encoder_counts(q, self.rad_per_count) - z
                     for q, z in zip(self.plant.position, self.zero_counts))

    def tick(self, pwm: tuple[int, int]) -> bytes:
        """One firmware tick with these duties on the bridge: the plant's answer."""
        volts = [duty_to_voltage(p, self.driver) for p in pwm]
        for _ in range(self.steps_per_tick):
            self.plant.step(*volts)
        self.stats['ticks'] += 1
        return pins_frame(*self.counts(), self.estop)

    def serve(self, stop: threading.Event) -> None:
        """Answer every BRIDGE frame until ``stop`` or QEMU ends."""
        assert self.conn is not None
        self.conn.sendall(pins_frame(0, 0, self.estop))     # the pins at power-up
        while not stop.is_set():
            if not select.select([self.conn], [], [], 0.1)[0]:
                if self.qemu is not None and self.qemu.poll() is not None:
                    self.log(f'QEMU ended with {self.qemu.returncode}')
                    return
                continue
            data = self.conn.recv(65536)
            if not data:
                self.log('QEMU closed the plant channel')
                return
            ticks = self.frames.feed(data)
            self.stats['late_reads'] += len(ticks) > 1
            self.stats['max_ticks_per_read'] = max(self.stats['max_ticks_per_read'],
                                                   len(ticks))
            if ticks:
                self.conn.sendall(b''.join(self.tick(pwm) for pwm in ticks))

    def command(self, line: str) -> str:
        words = line.split()
        if not words:
            return ''
        if words[0] == 'estop' and len(words) == 2 and words[1] in ('on', 'off'):
            self.estop = words[1] == 'on'
            return line.strip()
        raise ValueError(f'{words[0]!r}: only "estop on|off" and "quit" reach the '
                         'emulated board')

    def close(self) -> None:
        if self.conn is not None:
            self.conn.close()
        if self.qemu is not None and self.qemu.poll() is None:
            self.qemu.terminate()
            try:
                self.qemu.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                self.qemu.kill()
                self.qemu.wait()
        if self.qemu is not None and self.qemu.stdout is not None:
            self.qemu.stdout.close()
        if os.path.lexists(self.link_path):
            os.unlink(self.link_path)
        shutil.rmtree(self._dir, ignore_errors=True)


def run(args) -> int:
    """Build the plant from the parameters, start QEMU, serve until quit/EOF/SIGTERM."""
    from twolink_core.parameter_file import build_scenario
    check_board_arguments(args)
    scenario = build_scenario(args.params, args.set)
    board = QemuBoard(scenario, args.watchdog_ms, args.estop, args.seed, args.link)
    # before QEMU starts: it inherits the priority (the emulated core's own CPU)
    take_timer_priority(board, args.realtime_priority)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    started = time.monotonic()
    try:
        print(board.start(), flush=True)
        if not args.no_stdin:
            threading.Thread(target=read_fault_commands, args=(board, stop),
                             daemon=True).start()
        board.serve(stop)
    except KeyboardInterrupt:
        pass
    finally:
        board.close()
        st = board.stats
        board.log(f'stats: seconds={time.monotonic() - started:.2f} '
                  + ' '.join(f'{k}={v}' for k, v in st.items())
                  + f' bad_frames={board.frames.bad_frames}')
    return 0


def main(argv: list[str] | None = None) -> int:
    return command_main('python -m twolink_hardware.qemu_mcu', __doc__,
                        add_board_arguments, run, argv)


if __name__ == '__main__':
    raise SystemExit(main())
