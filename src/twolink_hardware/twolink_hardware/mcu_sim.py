"""The virtual microcontroller behind ``twolink mcu-sim``: a pseudo-terminal that behaves
like the firmware, because it runs the firmware's core (:mod:`twolink_hardware.firmware`),
in front of the core's plant integrated in real time at the MCU's own clock.

Each tick of the MCU clock (1 ms): bytes from the host go to the core, the plant advances
one step with the bridge's voltage for the applied PWM (the driver model of
:mod:`twolink_core.model.motor`), the encoder pins step through the quadrature states up to the
plant's angle (the core decodes them: 4 counts per line, counts from 0 at power-up), and
the core's watchdog, e-stop and STATE stream run; what it queues goes to the host.

The device path printed first is a stable symlink to the current pty, so an unplugged and
replugged device comes back under the same name, as a USB CDC device does.
Faults (:class:`Faults`, settable at start and from stdin while it runs, one per line):
``corrupt RATE``, ``drop RATE`` (per byte, both directions), ``reset``, ``stall MS``,
``unplug [MS]`` / ``replug``, ``version N``, ``estop on|off``, ``quit``.
"""
from __future__ import annotations

from dataclasses import dataclass
import os
import random
import shutil
import signal
import sys
import tempfile
import threading
import time
import tty

from twolink_core.device.protocol import Status
from twolink_core.loop import kernel
from twolink_core.model.motor import duty_to_voltage
from twolink_core.model.plant import Plant
from twolink_core.sim.simulation import Scenario
from twolink_hardware.firmware import FirmwareDevice

#: quadrature pin states (A in bit 1, B in bit 0) for count n: GRAY[n % 4]
GRAY = (0, 1, 3, 2)
#: a hung MCU is reset by its hardware watchdog after this long (the LPC1768 port's WDT)
HARDWARE_WATCHDOG_MS = 100
#: a tick loop woken at most this late replays the ticks it missed (below the firmware's
#: shortest host watchdog, 50 ms, so a replay never trips it)
REPLAY_MAX_MS = 20


@dataclass
class Faults:
    """The switches a test or a user flips on the virtual MCU."""
    corrupt_rate: float = 0.0       # per byte: one random bit flipped
    drop_rate: float = 0.0          # per byte: lost
    protocol_version: int | None = None     # claim another version (None: the real one)
    estop: bool = False


class PtyLink:
    """A pty whose slave is reachable under a stable symlink; unplug closes it (the host
    sees an empty read), replug opens a new one under the same name."""

    def __init__(self, link_path: str | None = None) -> None:
        self._dir: str | None = None          # made here: removed by close()
        if link_path is None:
            self._dir = tempfile.mkdtemp(prefix='twolink-mcu-')
            link_path = os.path.join(self._dir, 'tty')
        self.link_path = link_path
        self.master: int | None = None
        self._slave: int | None = None
        self._out = bytearray()
        self.dropped_bytes = 0
        self.plug()

    def plug(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)                    # bytes through unchanged, as a CDC port
        os.set_blocking(master, False)
        tmp = f'{self.link_path}.new'
        if os.path.lexists(tmp):
            os.unlink(tmp)
        os.symlink(os.ttyname(slave), tmp)
        os.replace(tmp, self.link_path)
        self.master, self._slave = master, slave

    def unplug(self) -> None:
        self._out.clear()
        for fd in (self.master, self._slave):
            if fd is not None:
                os.close(fd)
        self.master = self._slave = None

    @property
    def plugged(self) -> bool:
        return self.master is not None

    def read(self) -> bytes:
        if self.master is None:
            return b''
        try:
            return os.read(self.master, 4096)
        except (BlockingIOError, OSError):
            return b''

    #: bytes held for a host that is not reading, as a USB CDC endpoint's buffers would;
    #: beyond it whole writes are dropped
    OUT_CAPACITY = 4096

    def write(self, data: bytes) -> None:
        """Queue ``data`` and write what the pty takes now (partial writes kept)."""
        if self.master is None:
            self._out.clear()
            return
        if len(self._out) + len(data) <= self.OUT_CAPACITY:
            self._out += data
        else:
            self.dropped_bytes += len(data)
        while self._out:
            try:
                n = os.write(self.master, self._out)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                self._out.clear()             # the host side is gone
                break
            del self._out[:n]

    def close(self) -> None:
        self.unplug()
        if os.path.lexists(self.link_path):
            os.unlink(self.link_path)
        if self._dir is not None:
            shutil.rmtree(self._dir, ignore_errors=True)
            self._dir = None


class VirtualMcu:
    """The firmware core, the plant and the pty, advanced by :meth:`run_for` or
    :meth:`serve` at the MCU's clock (``time.monotonic_ns``, microseconds on the wire)."""

    def __init__(self, scenario: Scenario, link: PtyLink, faults: Faults | None = None,
                 stream_rate_hz: int = 1000, watchdog_ms: int = 50,
                 seed: int | None = None, log=None) -> None:
        self.scenario = scenario
        self.link = link
        self.faults = faults or Faults()
        self.stream_rate_hz = stream_rate_hz
        self.watchdog_ms = watchdog_ms
        self.rng = random.Random(seed)
        self.log = log or (lambda text: print(f'mcu-sim: {text}', file=sys.stderr,
                                              flush=True))
        robot = scenario.robot
        self.period_s = scenario.timing.plant_period_s
        self.plant = Plant(robot, self.period_s, scenario.plant.substeps,
                           scenario.plant.initial_position_rad)
        self.rad_per_count = robot.encoder.rad_per_count
        self._t0_ns = time.monotonic_ns()
        self._lock = threading.Lock()
        self._stall_start_us = self._stall_until_us = 0
        self._replug_at_us: int | None = None
        self.resets = 0
        self.stats = dict.fromkeys(('bytes_in', 'bytes_out', 'frames_in', 'frames_out',
                                    'armed_ticks', 'late_ticks', 'late_wakeups',
                                    'unrun_ticks', 'host_silence_max_ms'), 0)
        self.boot()

    # -- clock and lifecycle ------------------------------------------------------------
    def now_us(self) -> int:
        return (time.monotonic_ns() - self._t0_ns) // 1000

    def boot(self) -> None:
        """Power-up: new boot id, counters at 0 wherever the arm is, outputs off."""
        self.device = FirmwareDevice(self.rng.getrandbits(32), self.now_us(),
                                     self.stream_rate_hz, self.watchdog_ms,
                                     self.faults.protocol_version)
        self.device.set_estop(self.faults.estop)
        self._zero_counts = tuple(kernel.encoder_counts(q, self.rad_per_count)
                                  for q in self.plant.position)
        self._pin_count = [0, 0]
        self._frames_seen = 0
        self._last_status = 0
        self._last_rx_us = self.now_us()

    # -- faults -------------------------------------------------------------------------
    def command(self, line: str) -> str:
        """Apply one fault switch (the stdin protocol); returns what was done."""
        words = line.split()
        if not words:
            return ''
        verb, args = words[0], words[1:]
        with self._lock:
            if verb in ('corrupt', 'drop'):
                rate = float(args[0])
                if not 0.0 <= rate <= 1.0:
                    raise ValueError(f'{verb} rate {rate} outside [0, 1]')
                setattr(self.faults, f'{verb}_rate', rate)
            elif verb == 'reset':
                self.resets += 1
                self.boot()
                self.log(f'reset: boot id {self.device.boot_id:08x}, counts 0')
            elif verb == 'stall':
                self._stall_start_us = self.now_us()
                self._stall_until_us = self._stall_start_us + int(float(args[0]) * 1000)
            elif verb == 'unplug':
                self.link.unplug()
                self._replug_at_us = (self.now_us() + int(float(args[0]) * 1000)
                                      if args else None)
            elif verb == 'replug':
                if not self.link.plugged:
                    self.link.plug()
                self._replug_at_us = None
            elif verb == 'version':
                self.faults.protocol_version = int(args[0])
                self.device.config.protocol_version = int(args[0])
            elif verb == 'estop':
                self.faults.estop = args[0] == 'on'
                self.device.set_estop(self.faults.estop)
            else:
                raise ValueError(f'unknown fault {verb!r}')
        return line.strip()

    def _mangle(self, data: bytes) -> bytes:
        if not data or (self.faults.corrupt_rate == 0.0 and self.faults.drop_rate == 0.0):
            return data
        out = bytearray()
        for byte in data:
            if self.rng.random() < self.faults.drop_rate:
                continue
            if self.rng.random() < self.faults.corrupt_rate:
                byte ^= 1 << self.rng.randrange(8)
            out.append(byte)
        return bytes(out)

    # -- one tick -----------------------------------------------------------------------
    def _drive_encoders(self) -> None:
        for j, q in enumerate(self.plant.position):
            target = kernel.encoder_counts(q, self.rad_per_count) - self._zero_counts[j]
            n = self._pin_count[j]
            step = 1 if target > n else -1
            while n != target:
                n += step
                self.device.set_encoder(j, GRAY[n % 4])
            self._pin_count[j] = n

    def tick(self, now_us: int, plant_steps: int = 1, receive: bool = True) -> None:
        """One MCU clock tick at ``now_us``, after ``plant_steps`` plant periods;
        ``receive``: take the bytes the host has sent (a replayed tick does not)."""
        with self._lock:
            if self._replug_at_us is not None and now_us >= self._replug_at_us:
                self.link.plug()
                self._replug_at_us = None
            stalled = now_us < self._stall_until_us
            if stalled and now_us - self._stall_start_us >= HARDWARE_WATCHDOG_MS * 1000:
                self.log('hardware watchdog: hung for '
                         f'{HARDWARE_WATCHDOG_MS} ms, resetting')
                self._stall_until_us = 0
                self.resets += 1
                self.boot()
                stalled = False
            incoming = self._mangle(self.link.read()) if receive else b''
            if not stalled:
                if incoming:
                    self._note_host_silence(now_us)
                    self._last_rx_us = now_us
                    self.stats['bytes_in'] += len(incoming)
                self.device.receive(incoming, now_us)
            # a hung MCU's timer keeps the last duty on the pins: the plant feels it
            drv = self.scenario.robot.driver
            volts = [duty_to_voltage(self.device.pwm(j), drv) for j in (0, 1)]
            for _ in range(plant_steps):
                self.plant.step(*volts)
            self._drive_encoders()
            if not stalled:
                self.device.tick(now_us)
                self._report(now_us)
                out = self.device.take_tx()
                self.stats['bytes_out'] += len(out)
                self.stats['frames_out'] += out.count(0)
                self.link.write(self._mangle(out))
                self._count_cycle(receive)

    def _note_host_silence(self, now_us: int) -> None:
        """Bytes came at ``now_us``: the longest silence of the host while the device was
        armed is a stat, ``host_silence_max_ms`` (a lower bound of what its watchdog
        measures: the firmware counts from the last valid frame, a corrupted one is
        bytes without a frame)."""
        if not self.device.status & Status.DISARMED:
            self.stats['host_silence_max_ms'] = max(self.stats['host_silence_max_ms'],
                                                    (now_us - self._last_rx_us) // 1000)

    def _count_cycle(self, received: bool = True) -> None:
        """While armed: a tick with no new frame from the host since the last is late (a
        replayed tick, which takes no bytes, is not the host's lateness)."""
        frames = self.device.frames_ok
        if not self.device.status & Status.DISARMED:
            self.stats['armed_ticks'] += 1
            if received and frames == self._frames_seen:
                self.stats['late_ticks'] += 1
        self.stats['frames_in'] += frames - self._frames_seen
        self._frames_seen = frames

    def _report(self, now_us: int) -> None:
        """Log latched faults as they happen (the tests read the times)."""
        status = self.device.status
        new = status & ~self._last_status & (Status.WATCHDOG | Status.ESTOP)
        if new & Status.WATCHDOG:
            self.log(f'watchdog tripped: PWM 0 {(now_us - self._last_rx_us) / 1000:.1f} ms '
                     'after the last byte from the host')
        if new & Status.ESTOP:
            self.log('e-stop: PWM 0, latched')
        self._last_status = status

    def serve(self, stop: threading.Event) -> None:
        """Tick every plant period until ``stop``. The MCU's clock is the wall clock. A
        tick that comes up to :data:`REPLAY_MAX_MS` late (this process was descheduled:
        on a VM with steal time, one wake-up in five, seen) first replays the ticks it
        missed, each at its grid point and without the host's bytes, as a
        microcontroller's timer would have run them; the host's bytes go to the tick due
        last, so they are stamped within a period of their arrival. Later than that (the
        simulator hung), it integrates the plant steps it missed with the held voltages
        and runs the firmware once, at the grid point due last: replaying a long stall
        would trip the watchdog for a stall of the simulator, not of the host; those
        missed ticks, which the firmware never ran, are the stat ``unrun_ticks``."""
        period_us = int(round(self.period_s * 1e6))
        replay_max = max(1, (REPLAY_MAX_MS * 1000) // period_us)
        next_us = self.now_us()
        while not stop.is_set():
            steps = 1 + max(0, (self.now_us() - next_us) // period_us)
            if 1 < steps <= replay_max:
                for k in range(steps - 1):
                    self.tick(next_us + k * period_us, 1, receive=False)
                next_us += (steps - 1) * period_us
                self.stats['late_wakeups'] += 1
                steps = 1
            # the timer's grid point due last (a hardware timer keeps its grid)
            self.tick(next_us + (steps - 1) * period_us, steps)
            self.stats['late_wakeups'] += steps > 1
            self.stats['unrun_ticks'] += steps - 1
            next_us += steps * period_us
            delay = (next_us - self.now_us()) / 1e6
            if delay > 0:
                time.sleep(delay)


def read_fault_commands(board, stop: threading.Event) -> None:
    """Apply the fault switches read from stdin, one per line, to ``board`` (a
    :class:`VirtualMcu` or another board with ``command`` and ``log``) until ``quit`` or
    EOF, then set ``stop``."""
    for line in sys.stdin:
        if line.strip() == 'quit':
            break
        try:
            done = board.command(line)
            if done:
                board.log(f'fault: {done}')
        except (ValueError, IndexError) as err:
            board.log(f'ignored {line.strip()!r}: {err}')
    stop.set()


def take_timer_priority(mcu: VirtualMcu, priority: int) -> None:
    """Run the calling thread (the tick loop) with SCHED_FIFO at ``priority`` (0: normal
    scheduling). The board this stands in for has its own CPU: on a loaded host a tick
    loop that shares the host's time slices falls behind the wall clock (measured: half
    of all ticks late beside a realtime host, a recorder and a probe on two cores), which
    a microcontroller never does. Without the right to it, one line and normal
    scheduling."""
    if priority <= 0:
        return
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (PermissionError, OSError) as err:
        mcu.log(f'realtime priority {priority} refused ({err}): normal scheduling')


def serve_forever(scenario: Scenario, faults: Faults, stream_rate_hz: int,
                  watchdog_ms: int, link_path: str | None, seed: int | None,
                  read_stdin: bool = True, priority: int = 0) -> int:
    """``twolink mcu-sim``: print the device path, serve until quit/EOF/SIGTERM."""
    link = PtyLink(link_path)
    mcu = VirtualMcu(scenario, link, faults, stream_rate_hz, watchdog_ms, seed)
    print(link.link_path, flush=True)
    stop = threading.Event()
    if read_stdin:
        threading.Thread(target=read_fault_commands, args=(mcu, stop),
                         daemon=True).start()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    take_timer_priority(mcu, priority)
    started = time.monotonic()
    try:
        mcu.serve(stop)
    except KeyboardInterrupt:
        pass
    finally:
        link.close()
        elapsed = time.monotonic() - started
        st = mcu.stats
        st['dropped_bytes_out'] = link.dropped_bytes
        mcu.log(f'stats: seconds={elapsed:.2f} ' + ' '.join(f'{k}={v}' for k, v in st.items())
                + f' late_share={st["late_ticks"] / max(1, st["armed_ticks"]):.4f}')
    return 0


def add_board_arguments(parser) -> None:
    """The options every virtual board takes (this one and
    :mod:`twolink_hardware.qemu_mcu`): the plant, the watchdog, the e-stop, the device
    path, the seed, stdin and the priority."""
    parser.add_argument('--params', metavar='FILE', help='parameter file: the plant behind '
                        'the virtual MCU (robot.*, plant.*, timing.plant_rate_hz)')
    parser.add_argument('--set', action='append', default=[], metavar='NAME:=VALUE',
                        help='parameter override (repeatable)')
    parser.add_argument('--watchdog-ms', type=int, default=50,
                        help='command watchdog of the firmware (default 50)')
    parser.add_argument('--estop', action='store_true', help='start with the e-stop pressed')
    parser.add_argument('--link', metavar='PATH', default=None,
                        help='the device path to create (default: a fresh temporary one)')
    parser.add_argument('--seed', type=int, default=None, help='fault and boot-id seed')
    parser.add_argument('--no-stdin', action='store_true',
                        help='do not read fault commands from stdin')
    parser.add_argument('--realtime-priority', type=int, default=0, metavar='N',
                        help='run the tick loop with SCHED_FIFO priority N, as its own '
                        'board would not share the host\'s CPU (default 0: normal; '
                        '--hardware sim and qemu use one above the host\'s)')


def check_board_arguments(args) -> None:
    """Refuse a watchdog or priority out of range (ValueError, naming the option)."""
    if not 1 <= args.watchdog_ms <= 60000:
        raise ValueError(f'--watchdog-ms must be in [1, 60000], got {args.watchdog_ms}')
    if not 0 <= args.realtime_priority <= 99:
        raise ValueError(f'--realtime-priority must be in [0, 99], got '
                         f'{args.realtime_priority}')


def add_arguments(parser) -> None:
    """``twolink mcu-sim``'s options (also ``python -m twolink_hardware.mcu_sim``)."""
    add_board_arguments(parser)
    parser.add_argument('--rate', type=int, default=None, metavar='HZ',
                        help='STATE stream rate (default: timing.plant_rate_hz)')
    parser.add_argument('--corrupt-rate', type=float, default=0.0, metavar='P',
                        help='per byte, both directions: flip one bit')
    parser.add_argument('--drop-rate', type=float, default=0.0, metavar='P',
                        help='per byte, both directions: lose it')
    parser.add_argument('--protocol-version', type=int, default=None, metavar='N',
                        help='claim this protocol version (tests a mismatch)')


def run(args) -> int:
    """Build the plant from the parameters and serve (the verb's body)."""
    from twolink_core.parameter_file import build_scenario
    for name in ('corrupt_rate', 'drop_rate'):
        value = getattr(args, name)
        if not 0.0 <= value <= 1.0:
            raise ValueError(f'--{name.replace("_", "-")} must be in [0, 1], got {value}')
    if args.rate is not None and not 1 <= args.rate <= 10000:
        raise ValueError(f'--rate must be in [1, 10000] Hz, got {args.rate}')
    check_board_arguments(args)
    scenario = build_scenario(args.params, args.set)
    rate = args.rate or int(round(scenario.timing.plant_rate_hz))
    faults = Faults(args.corrupt_rate, args.drop_rate, args.protocol_version, args.estop)
    return serve_forever(scenario, faults, rate, args.watchdog_ms, args.link, args.seed,
                         read_stdin=not args.no_stdin, priority=args.realtime_priority)


def command_main(prog: str, doc: str, add_args, run_args, argv=None) -> int:
    """A board's command line: parse with ``add_args``, call ``run_args``; a bad option or
    parameter is one line and exit status 2."""
    import argparse

    from twolink_core.errors import InputError
    parser = argparse.ArgumentParser(prog=prog, description=doc.split('\n\n')[0])
    add_args(parser)
    args = parser.parse_args(argv)
    try:
        return run_args(args)
    except (ValueError, InputError) as err:
        print(f'{prog}: error: {err}', file=sys.stderr)
        return 2


def main(argv: list[str] | None = None) -> int:
    return command_main('twolink mcu-sim', __doc__, add_arguments, run, argv)


if __name__ == '__main__':
    raise SystemExit(main())
