"""The firmware on an emulated Cortex-M3 in front of the simulated plant: ``--hardware
qemu`` and ``python -m twolink_hardware.qemu_mcu``.

``qemu-system-arm -M mps2-an385`` runs the firmware's graph port
(``firmware/mps2_an385/main.c``, built by ``make -C firmware mps2``): the cross-compiled
core, soft-float, newlib's libm. This process is its surroundings, through a mailbox in
the board's PSRAM, which QEMU maps from a file this process maps too (:class:`Mailbox`):

* the timer: at every 1 ms of the wall clock the plant is stepped with the duties the
  firmware answered the last tick with (both L298N channels' pins), the tick's time,
  both encoders' counts (from 0 at power-up, as the quadrature decoder counts) and the
  e-stop input are posted, and a doorbell byte on UART1 wakes the core, which runs its
  tick and rings back. An answer not in by the next tick is waited for (up to
  :data:`ANSWER_WAIT_S`): a board's core answers within its tick, QEMU's when the host
  runs it, and stepping on with the duty before put on the motor what the firmware's
  STATE said it had replaced (4,116 of 142,105 ticks of an identification, whose fit
  takes the STATE's duty as applied);
* the USB serial: the host protocol's bytes between two rings in the mailbox and a pty
  (the device path printed first, a stable symlink to it), which the serial driver bridge
  opens as it would the LPC1768's. A host that does not read loses bytes at the pty, as
  from a USB CDC device; the emulated core never waits for it.

QEMU's UART models pass one byte per system call, and its WFI wake-ups on SysTick were
irregular: a byte stream and a timer inside the emulator could not keep 1 kHz beside the
graph on two cores (README). Faults from stdin, one per line: ``estop on|off``, ``quit``
(the virtual MCU's byte faults, stall and unplug are not emulated here).
"""
from __future__ import annotations

import ctypes
import mmap
import os
import random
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
from twolink_hardware.mcu_sim import PtyLink
from twolink_hardware.mcu_sim import add_board_arguments
from twolink_hardware.mcu_sim import check_board_arguments
from twolink_hardware.mcu_sim import command_main
from twolink_hardware.mcu_sim import read_fault_commands
from twolink_hardware.mcu_sim import take_timer_priority

MACHINE = 'mps2-an385'
#: where the firmware's two strap words live (``power_up_words`` in main.c, board.ld)
STRAPS_ADDRESS = 0x20000000
#: the board's 16 MB PSRAM at 0x21000000, which QEMU maps from a file: the mailbox
PSRAM_BYTES = 16 * 1024 * 1024
MAILBOX_MAGIC = 0x31514C54               # "TLQ1"
H2D_SIZE, D2H_SIZE = 4096, 8192
#: the firmware's tick
TICK_S = 1e-3
DOORBELL = b'T'
#: how long the plant waits past a tick for the firmware's answer to the one before
ANSWER_WAIT_S = 0.02


class Mailbox(ctypes.Structure):
    """``mailbox`` in firmware/mps2_an385/main.c (keep both alike): the tick's inputs
    and outputs and the host protocol's two byte rings; each side writes its own
    fields, ring indices run free and are masked."""
    _fields_ = [('magic', ctypes.c_uint32), ('tick_seq', ctypes.c_uint32),
                ('tick_time_us', ctypes.c_uint32), ('counts', ctypes.c_int32 * 2),
                ('estop', ctypes.c_uint32), ('done_seq', ctypes.c_uint32),
                ('bridge', ctypes.c_uint8 * 8), ('h2d_head', ctypes.c_uint32),
                ('h2d_tail', ctypes.c_uint32), ('d2h_head', ctypes.c_uint32),
                ('d2h_tail', ctypes.c_uint32), ('size', ctypes.c_uint32),
                ('reserved', ctypes.c_uint32 * 3), ('h2d', ctypes.c_uint8 * H2D_SIZE),
                ('d2h', ctypes.c_uint8 * D2H_SIZE)]


def bridge_pwm(duty: int, in1: int, in2: int) -> int:
    """The signed duty an L298N channel drives: IN1 alone forward, IN2 alone backward,
    both alike no drive."""
    if in1 and not in2:
        return duty
    if in2 and not in1:
        return -duty
    return 0


class MailboxLink:
    """The plant's side of the mailbox: the tick's inputs out, the bridge in, and the
    host protocol's bytes relayed through the two rings."""

    def __init__(self, buffer) -> None:
        self.box = Mailbox.from_buffer(buffer)

    def booted(self) -> bool:
        """The firmware has set up its side (its magic and layout size written)."""
        return self.box.magic == MAILBOX_MAGIC

    def layout_matches(self) -> bool:
        return self.box.size == ctypes.sizeof(Mailbox)

    def post_tick(self, time_us: int, counts, estop: bool) -> None:
        box = self.box
        box.tick_time_us = time_us & 0xFFFFFFFF
        box.counts[0], box.counts[1] = counts
        box.estop = 1 if estop else 0
        box.tick_seq = (box.tick_seq + 1) & 0xFFFFFFFF     # last: the inputs are whole

    def answered(self) -> bool:
        """The firmware has run the tick posted last."""
        return self.box.done_seq == self.box.tick_seq

    def bridge_pwm(self) -> tuple[int, int]:
        b = self.box.bridge
        return bridge_pwm(b[0], b[1], b[2]), bridge_pwm(b[3], b[4], b[5])

    def to_device(self, data: bytes) -> int:
        """Host bytes into the ring, as many as fit; returns how many."""
        box = self.box
        head = box.h2d_head
        n = min(len(data), H2D_SIZE - ((head - box.h2d_tail) & 0xFFFFFFFF))
        at = head % H2D_SIZE
        first = min(n, H2D_SIZE - at)
        base = ctypes.addressof(box.h2d)
        ctypes.memmove(base + at, data, first)
        ctypes.memmove(base, data[first:n], n - first)
        box.h2d_head = (head + n) & 0xFFFFFFFF          # last: the bytes are there
        return n

    def from_device(self) -> bytes:
        """The firmware's bytes since the last call."""
        box = self.box
        tail, head = box.d2h_tail, box.d2h_head
        n = (head - tail) & 0xFFFFFFFF
        at = tail % D2H_SIZE
        first = min(n, D2H_SIZE - at)
        base = ctypes.addressof(box.d2h)
        data = ctypes.string_at(base + at, first) + ctypes.string_at(base, n - first)
        box.d2h_tail = head
        return data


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
        shm = '/dev/shm' if os.path.isdir('/dev/shm') else None
        self._dir = tempfile.mkdtemp(prefix='twolink-qemu-', dir=shm)
        self.link = PtyLink(link_path)
        self.link_path = self.link.link_path
        self.qemu: subprocess.Popen | None = None
        self.doorbell: socket.socket | None = None
        self.mailbox: MailboxLink | None = None
        self._map: mmap.mmap | None = None
        self._to_device = bytearray()           # host bytes the ring had no room for
        self.pwm = (0, 0)
        self._t0_ns = time.monotonic_ns()
        self.stats = {'ticks': 0, 'unanswered_ticks': 0, 'waited_ticks': 0, 'late_wakeups': 0,
                      'bytes_in': 0, 'bytes_out': 0}

    def start(self, timeout_s: float = 30.0) -> str:
        """Build the firmware, start QEMU with the mailbox mapped, wait for the
        firmware's boot; return the device path (the pty's stable symlink)."""
        elf = build_board_firmware()
        if shutil.which('qemu-system-arm') is None:
            raise FirmwareBuildError('--hardware qemu needs qemu-system-arm '
                                     '(scripts/setup.sh installs it)')
        psram = os.path.join(self._dir, 'psram')
        with open(psram, 'wb') as f:
            f.truncate(PSRAM_BYTES)
        fd = os.open(psram, os.O_RDWR)
        try:
            self._map = mmap.mmap(fd, mmap.PAGESIZE * (1 + ctypes.sizeof(Mailbox)
                                                       // mmap.PAGESIZE))
        finally:
            os.close(fd)
        self.mailbox = MailboxLink(self._map)
        server = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        server.bind(os.path.join(self._dir, 'doorbell.sock'))
        server.listen(1)
        server.settimeout(timeout_s)
        argv = ['qemu-system-arm', '-M', f'{MACHINE},memory-backend=psram',
                '-object', f'memory-backend-file,id=psram,size={PSRAM_BYTES},'
                           f'mem-path={psram},share=on',
                '-nographic', '-monitor', 'none',
                '-chardev', f'socket,id=doorbell,path={self._dir}/doorbell.sock',
                '-serial', 'null', '-serial', 'chardev:doorbell', '-kernel', str(elf),
                '-device', f'loader,addr={STRAPS_ADDRESS:#x},data={self.noise:#x},'
                           'data-len=4',
                '-device', f'loader,addr={STRAPS_ADDRESS + 4:#x},data={self.watchdog_ms},'
                           'data-len=4']
        self.qemu = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT)
        try:
            self.doorbell, _ = server.accept()
        except OSError as err:
            raise FirmwareBuildError(f'QEMU did not connect its UART ({err}): '
                                     f'{self._qemu_output()}') from err
        finally:
            server.close()
        # the firmware rings once when its side of the mailbox is set up
        if not select.select([self.doorbell], [], [], timeout_s)[0] \
                or not self.doorbell.recv(16) or not self.mailbox.booted():
            raise FirmwareBuildError(f'the firmware did not boot in QEMU: '
                                     f'{self._qemu_output()}')
        self.doorbell.setblocking(False)
        if not self.mailbox.layout_matches():
            raise FirmwareBuildError(
                f'the firmware\'s mailbox is {self.mailbox.box.size} bytes, this side\'s '
                f'{ctypes.sizeof(Mailbox)}: rebuild both (make -C firmware mps2)')
        self.log(f'QEMU {MACHINE} pid {self.qemu.pid}: host protocol on {self.link_path}, '
                 f'boot noise {self.noise:08x}')
        return self.link_path

    def _qemu_output(self) -> str:
        if self.qemu is not None and self.qemu.poll() is not None and self.qemu.stdout:
            return self.qemu.stdout.read().decode(errors='replace').strip()
        return '(QEMU still running)'

    def counts(self) -> tuple[int, int]:
        return tuple(kernel.encoder_counts(q, self.rad_per_count) - z
                     for q, z in zip(self.plant.position, self.zero_counts))

    def now_us(self) -> int:
        return (time.monotonic_ns() - self._t0_ns) // 1000

    def tick(self, time_us: int, plant_ticks: int = 1) -> None:
        """The plant advanced by ``plant_ticks`` firmware ticks with the bridge's duties
        held, then the firmware's tick at ``time_us`` posted and its doorbell rung."""
        if self.stats['ticks'] and not self._await_answer(ANSWER_WAIT_S):
            self.stats['unanswered_ticks'] += 1     # the firmware late past the wait
        volts = [duty_to_voltage(p, self.driver) for p in self.pwm]
        for _ in range(self.steps_per_tick * plant_ticks):
            self.plant.step(*volts)
        self.mailbox.post_tick(time_us, self.counts(), self.estop)
        self.stats['ticks'] += 1
        try:
            self.doorbell.send(DOORBELL)
        except BlockingIOError:
            pass                                    # QEMU not reading: rung already

    def _await_answer(self, timeout_s: float) -> bool:
        """Until the firmware has answered the tick posted last (its duties then taken) or
        ``timeout_s`` passed; returns whether it answered. The host protocol's bytes are
        relayed meanwhile: without that, a QEMU late for tick after tick kept the plant's
        process waiting here and the bridge heard nothing from the device for so long
        that it connected again (seen once in the suite: the device disarmed)."""
        deadline = time.monotonic() + timeout_s
        self.stats['waited_ticks'] += not self.mailbox.answered()
        while not self.mailbox.answered():
            left = deadline - time.monotonic()
            watched = [self.doorbell]
            if self.link.master is not None:
                watched.append(self.link.master)
            readable = select.select(watched, [], [], left)[0] if left > 0.0 else []
            if not readable:
                return False
            if self.doorbell in readable:
                try:
                    if not self.doorbell.recv(4096):
                        return False                # QEMU closed it: serve() ends
                except BlockingIOError:
                    pass
            self._relay()
        self.pwm = self.mailbox.bridge_pwm()
        return True

    def _relay(self) -> None:
        """The host protocol's bytes between the pty and the mailbox's rings: from the
        host as they come, to the host through the pty's buffer (a host that does not
        read loses bytes there, as from a USB CDC device; the emulated core never
        waits for it)."""
        incoming = self.link.read()
        if incoming:
            self.stats['bytes_in'] += len(incoming)
            self._to_device += incoming
        if self._to_device:
            del self._to_device[:self.mailbox.to_device(bytes(self._to_device))]
        out = self.mailbox.from_device()
        if out:
            self.stats['bytes_out'] += len(out)
            self.link.write(out)

    def serve(self, stop: threading.Event) -> None:
        """The firmware's 1 kHz timer on the wall clock's 1 ms grid until ``stop`` or
        QEMU ends: the plant stepped with the duties the firmware answered last, the
        tick posted; between ticks the host's bytes relayed both ways as they come. A
        late wake-up (this process descheduled) integrates the plant ticks it missed
        with the duties held and posts one tick at the grid point due last, as mcu_sim's
        timer does."""
        assert self.doorbell is not None and self.mailbox is not None
        period_us = round(TICK_S * 1e6)
        self._t0_ns = time.monotonic_ns()
        next_us = 0
        while not stop.is_set():
            now = self.now_us()
            if now >= next_us:
                ticks = 1 + (now - next_us) // period_us
                self.stats['late_wakeups'] += ticks > 1
                self.tick(next_us + (ticks - 1) * period_us, ticks)
                next_us += ticks * period_us
                self._relay()                       # also while behind: the host hears it
                continue
            watched = [self.doorbell]
            if self.link.master is not None:
                watched.append(self.link.master)
            readable = select.select(watched, [], [], (next_us - now) / 1e6)[0]
            if self.doorbell in readable:
                try:
                    if not self.doorbell.recv(4096):
                        self.log('QEMU closed the doorbell channel')
                        return
                except BlockingIOError:
                    pass
                self.pwm = self.mailbox.bridge_pwm()
            self._relay()
            if self.qemu is not None and self.qemu.poll() is not None:
                self.log(f'QEMU ended with {self.qemu.returncode}')
                return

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
        if self.doorbell is not None:
            self.doorbell.close()
        if self.qemu is not None and self.qemu.poll() is None:
            self.qemu.terminate()
            try:
                self.qemu.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                self.qemu.kill()
                self.qemu.wait()
        if self.qemu is not None and self.qemu.stdout is not None:
            self.qemu.stdout.close()
        self.mailbox = None                   # its view of the map goes before the map
        if self._map is not None:
            try:
                self._map.close()
            except BufferError:
                pass
        self.link.close()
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
                  + ' '.join(f'{k}={v}' for k, v in st.items()))
    return 0


def main(argv: list[str] | None = None) -> int:
    return command_main('python -m twolink_hardware.qemu_mcu', __doc__,
                        add_board_arguments, run, argv)


if __name__ == '__main__':
    raise SystemExit(main())
