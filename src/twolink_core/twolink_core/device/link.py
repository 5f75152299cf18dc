"""The host's side of the device protocol as a state machine without I/O: what the serial
driver bridge sends and how it reads what the microcontroller streams.

Lifecycle (after ros2_control's hardware components): *configure* = open the port and
handshake (:meth:`DeviceLink.connected`, HELLO repeated until HELLO_ACK), *activate* =
ENABLE (:meth:`DeviceLink.activate`), a fault deactivates. The first handshake fixes the
device's boot id; a later one with another boot id means the MCU was reset and its counts
restarted at 0, so the encoder reference is lost: the link latches
:attr:`DeviceLink.reference_lost` and refuses to activate until :meth:`DeviceLink.rehome`.
A version or schema mismatch raises :class:`HandshakeError` naming both sides' values.
"""
from __future__ import annotations

from dataclasses import dataclass
import enum
import math

from twolink_core.config import Config
from twolink_core.config import spec
from twolink_core.control.trajectory import REST_POSE_RAD
from twolink_core.device import protocol as proto
from twolink_core.device.loop_setup import DeviceLoopSetup
from twolink_core.device.loop_setup import DeviceTerms
from twolink_core.errors import InputError
from twolink_core.errors import ParameterError
from twolink_core.loop import kernel

BACKENDS = ('sim', 'serial')


@dataclass(frozen=True)
class DeviceBackendConfig(Config):
    """The driver bridge's backend (parameters ``driver.*``): the simulated plant's
    topics, or the microcontroller on a serial port."""

    backend: str = spec('sim', 'sim: the plant node\'s joint_states; serial: the device '
                        'on driver.port', choices=BACKENDS)
    port: str = spec('', 'Device path or pyserial URL (backend serial)')
    baudrate: int = spec(921600, 'Serial baud rate (ignored by USB CDC and ptys)',
                         lo=9600, hi=12_000_000)
    home_position_rad: tuple = spec(REST_POSE_RAD, 'Pose (q1, q2) of the arm when the '
                                    'device powered up or was re-homed: the encoder '
                                    'counts are relative to it', unit='rad')
    autostart: bool = spec(True, 'Publish and drive once configured; false: wait for a '
                           'call of the bridge\'s ~/start (the runner\'s start gate)')
    reconnect_max_s: float = spec(1.0, 'Longest wait between reconnection attempts',
                                  lo=0.01, hi=60.0, unit='s')
    report_applied: bool = spec(False, 'With the loop on the host: also publish on '
                                'device/terms the voltage each STATE says the device '
                                'applied (the identification\'s record pairs it with the '
                                'samples); off, a recorder of every topic does not take '
                                '1 kHz more from the bridge', read_only=True)

    def validate(self) -> None:
        if self.backend == 'serial' and not self.port:
            raise ParameterError('driver.port', self.port, 'is needed with backend serial')
        q = self.home_position_rad
        if len(q) != 2 or not all(isinstance(v, (int, float)) and math.isfinite(v)
                                  for v in q):
            raise ParameterError('driver.home_position_rad', q, 'must be two finite angles')
        object.__setattr__(self, 'home_position_rad', (float(q[0]), float(q[1])))


class HandshakeError(InputError):
    """The device speaks another protocol version or message schema."""


#: how the event of a device that disarmed itself (its watchdog, its e-stop) begins
FAULT_EVENT = 'fault: device disarmed'


class FaultWatch:
    """What a program that drives the arm from the host (the identification) learns from
    the bridge's device task on /diagnostics (``faults``, ``last_fault_bits``): each new
    fault once, as ``'watchdog'`` (a stalled host: the program may arm the device again
    and go on), ``'estop'`` (the operator's: it stops) or ``'disarmed'`` (anything else)."""

    def __init__(self) -> None:
        self.seen = 0

    def update(self, faults: int, fault_bits: int) -> str | None:
        """The kind of a fault not seen before (``fault_bits``: the status of the STATE
        that disarmed), or None."""
        if faults <= self.seen:
            return None
        self.seen = faults
        if fault_bits & proto.Status.ESTOP:
            return 'estop'
        return 'watchdog' if fault_bits & proto.Status.WATCHDOG else 'disarmed'


class LinkState(enum.Enum):
    DISCONNECTED = 'disconnected'
    HANDSHAKING = 'handshaking'
    INACTIVE = 'inactive'          # configured: streaming, outputs off
    ACTIVE = 'active'              # ENABLE sent and the device reports armed


@dataclass(frozen=True)
class DeviceInfo:
    """What HELLO_ACK told us."""
    version: int
    boot_id: int
    firmware_id: str
    stream_rate_hz: int
    watchdog_ms: int


@dataclass(frozen=True)
class DeviceSample:
    """One STATE: counts unwrapped from int32, time unwrapped from u32 microseconds."""
    mcu_time_us: int
    counts: tuple[int, int]
    pwm: tuple[int, int]
    status: proto.Status
    rx_errors: int
    last_cmd_sequence: int


class Unwrap:
    """A counter of ``bits`` bits (two's complement) as an unbounded integer."""

    def __init__(self, bits: int) -> None:
        self.modulus = 1 << bits
        self.last: int | None = None
        self.value = 0

    def __call__(self, raw: int) -> int:
        raw %= self.modulus
        if self.last is None:
            self.value = raw if raw < self.modulus // 2 else raw - self.modulus
        else:
            diff = (raw - self.last) % self.modulus
            if diff >= self.modulus // 2:
                diff -= self.modulus
            self.value += diff
        self.last = raw
        return self.value


class Backoff:
    """Reconnection delays: ``first_s`` doubling up to ``max_s``; :meth:`reset` on success."""

    def __init__(self, first_s: float = 0.05, max_s: float = 1.0) -> None:
        self.first_s, self.max_s = first_s, max_s
        self.reset()

    def reset(self) -> None:
        self._next = self.first_s

    def next_delay(self) -> float:
        delay = self._next
        self._next = min(self.max_s, self._next * 2.0)
        return delay


class DeviceLink:
    """Frames to send and samples received, with the lifecycle above."""

    def __init__(self, hello_interval_s: float = 0.1) -> None:
        self.hello_interval_s = hello_interval_s
        self.state = LinkState.DISCONNECTED
        self.info: DeviceInfo | None = None
        self.boot_id: int | None = None
        #: the status bits of the STATE with which the device last disarmed itself
        self.last_fault = proto.Status(0)
        self.reference_lost = False
        self.reader = proto.FrameReader()
        self._sequence = 0
        self._last_hello = -1e9
        self._want_active = False
        self.events: list[str] = []
        self.loop: DeviceLoopSetup | None = None     #: controller.location device
        self.terms: list[DeviceTerms] = []
        self._outbox = bytearray()                   # frames decided while receiving
        self._now_s = 0.0
        self._new_boot()

    def _new_boot(self) -> None:
        self._counts = (Unwrap(32), Unwrap(32))
        self._time = Unwrap(32)

    def _frame(self, msg_type: proto.MsgType, **fields) -> bytes:
        self._sequence = (self._sequence + 1) & 0xFFFF
        return proto.encode(msg_type, self._sequence, **fields)

    def take_events(self) -> list[str]:
        events, self.events = self.events, []
        return events

    def take_terms(self) -> list[DeviceTerms]:
        terms, self.terms = self.terms, []
        return terms

    def take_outbox(self) -> bytes:
        """Frames decided while receiving (the device loop's configuration)."""
        out, self._outbox = bytes(self._outbox), bytearray()
        return out

    def _frames(self, messages) -> bytes:
        return b''.join(self._frame(t, **fields) for t, fields in messages)

    # -- the device loop ----------------------------------------------------------------
    def set_loop(self, sections, watchdog_ms: int, now_s: float) -> bytes:
        """Close the loop on the device with these CONFIG sections: configured at once if
        the device is connected, else after the handshake; later calls send what
        changed."""
        if self.loop is None:
            self.loop = DeviceLoopSetup(sections, watchdog_ms)
            if self.state in (LinkState.INACTIVE, LinkState.ACTIVE):
                return self._frames(self.loop.start(now_s))
            return b''
        return self._frames(self.loop.update(sections, now_s))

    @property
    def device_loop(self) -> bool:
        """Whether the device closes the loop now (its LOCATION acknowledged)."""
        return self.loop is not None and self.loop.ready

    def reference(self, t_us: int, q, qd, qdd) -> bytes:
        """REF: a reference point for device time ``t_us`` (device loop ready only)."""
        if not self.device_loop or self.state in (LinkState.DISCONNECTED,
                                                  LinkState.HANDSHAKING):
            return b''
        return self._frame(proto.MsgType.REF, t_us=t_us & 0xFFFFFFFF, q1=q[0], q2=q[1],
                           qd1=qd[0], qd2=qd[1], qdd1=qdd[0], qdd2=qdd[1])

    # -- lifecycle ------------------------------------------------------------------
    def connected(self, now_s: float) -> bytes:
        """The port is open: start the handshake."""
        self.state = LinkState.HANDSHAKING
        self.reader = proto.FrameReader()
        self._last_hello = now_s
        return self._frame(proto.MsgType.HELLO, schema_hash=proto.SCHEMA_HASH)

    def disconnected(self) -> None:
        self.state = LinkState.DISCONNECTED

    def poll(self, now_s: float) -> bytes:
        """HELLO again while the device has not answered (it may have missed it); the
        device loop's unacknowledged configuration again."""
        self._now_s = now_s
        if self.state is LinkState.HANDSHAKING and \
                now_s - self._last_hello >= self.hello_interval_s:
            self._last_hello = now_s
            return self._frame(proto.MsgType.HELLO, schema_hash=proto.SCHEMA_HASH)
        if self.loop is not None and self.state is not LinkState.DISCONNECTED:
            return self._frames(self.loop.poll(now_s))
        return b''

    def activate(self) -> bytes:
        """ENABLE, unless the encoder reference is lost or a device loop is not yet set
        up (then nothing is sent)."""
        if self.reference_lost or self.state in (LinkState.DISCONNECTED,
                                                 LinkState.HANDSHAKING):
            return b''
        if self.loop is not None and not self.loop.ready:
            return b''
        self._want_active = True
        return self._frame(proto.MsgType.ENABLE)

    def deactivate(self) -> bytes:
        self._want_active = False
        if self.state is LinkState.ACTIVE:
            self.state = LinkState.INACTIVE
        return self._frame(proto.MsgType.DISABLE)

    def clear_fault(self) -> bytes:
        """CLEAR_FAULT then ENABLE: the user's explicit re-arm after a latched fault."""
        return self._frame(proto.MsgType.CLEAR_FAULT) + self.activate()

    def rehome(self) -> None:
        """The user vouches the arm is at the home pose: the reference is valid again."""
        self.reference_lost = False
        self.events.append('encoder reference re-homed')

    def command(self, duty1: int, duty2: int, host_time_us: int) -> bytes:
        """CMD with the integer duties (:func:`twolink_core.model.motor.pwm_to_duty`)."""
        return self._frame(proto.MsgType.CMD, host_time_us=host_time_us & 0xFFFFFFFF,
                           pwm1=duty1, pwm2=duty2, enable=proto.ENABLE_BOTH)

    @property
    def may_drive(self) -> bool:
        return self.state is LinkState.ACTIVE and not self.reference_lost

    @property
    def arming(self) -> bool:
        """ENABLE sent, the device's confirmation not yet seen."""
        return self.state is LinkState.INACTIVE and self._want_active and \
            not self.reference_lost

    # -- receiving --------------------------------------------------------------------
    def receive(self, data: bytes) -> list[DeviceSample]:
        """Samples completed by ``data``; HELLO_ACK handled on the way."""
        samples = []
        for frame in self.reader.feed(data):
            if frame.type is proto.MsgType.HELLO_ACK:
                self._on_hello_ack(frame)
            elif frame.type is proto.MsgType.STATE and self.state not in (
                    LinkState.DISCONNECTED, LinkState.HANDSHAKING):
                samples.append(self._on_state(frame))
            elif frame.type is proto.MsgType.TERMS and self.device_loop:
                self.terms.append(DeviceTerms(
                    frame.mcu_time_us, frame.ref_time_us, proto.TermsFlags(frame.flags),
                    {name: (frame.fields[f'{name}1'], frame.fields[f'{name}2'])
                     for name in proto.TERMS_PAIRS}))
            elif frame.type is proto.MsgType.CONFIG_ACK and self.loop is not None:
                was = self.loop.state
                self._outbox += self._frames(self.loop.acknowledged(
                    frame.section, frame.joint, frame.result, self._now_s))
                if self.loop.state == 'refused' and was != 'refused':
                    self.events.append(self.loop.refusal)
                elif self.loop.state == 'ready' and was != 'ready':
                    self.events.append('the device closes the loop (location device, '
                                       f'watchdog {self.loop.watchdog_ms} ms)')
        return samples

    def _on_hello_ack(self, frame: proto.Frame) -> None:
        if frame.version != proto.PROTOCOL_VERSION:
            raise HandshakeError(f'device protocol version {frame.version}, host speaks '
                                 f'{proto.PROTOCOL_VERSION}')
        if frame.schema_hash != proto.SCHEMA_HASH:
            raise HandshakeError(f'device schema hash 0x{frame.schema_hash:08x}, host '
                                 f'0x{proto.SCHEMA_HASH:08x} (different message layouts)')
        info = DeviceInfo(frame.version, frame.boot_id,
                          proto.firmware_id_text(frame.firmware_id), frame.stream_rate_hz,
                          frame.watchdog_ms)
        if self.state is not LinkState.HANDSHAKING:
            return                              # a repeated ACK to a repeated HELLO
        if self.boot_id is not None and info.boot_id != self.boot_id:
            self.reference_lost = True
            self._want_active = False
            self._new_boot()
            self.events.append(f'device reset (boot id {self.boot_id:08x} -> '
                               f'{info.boot_id:08x}): encoder reference lost')
        self.boot_id = info.boot_id
        self.info = info
        self.state = LinkState.INACTIVE
        if self.loop is not None:                # configure (again) before arming
            self._outbox += self._frames(self.loop.start(self._now_s))
        self.events.append(f'handshake: {info.firmware_id}, boot id {info.boot_id:08x}, '
                           f'{info.stream_rate_hz} Hz, watchdog {info.watchdog_ms} ms')

    def _on_state(self, frame: proto.Frame) -> DeviceSample:
        status = proto.Status(frame.status)
        armed = not status & proto.Status.DISARMED
        if armed and self.state is LinkState.INACTIVE and self._want_active:
            self.state = LinkState.ACTIVE
            self.events.append('active: the device is armed')
        elif not armed and self.state is LinkState.ACTIVE:
            self.state = LinkState.INACTIVE
            self._want_active = False
            why = ', '.join(s.name.lower() for s in (proto.Status.WATCHDOG,
                                                     proto.Status.ESTOP) if status & s)
            self.last_fault = status
            self.events.append(f'{FAULT_EVENT} ({why or "disabled"})')
        return DeviceSample(self._time(frame.mcu_time_us),
                            (self._counts[0](frame.counts1), self._counts[1](frame.counts2)),
                            (frame.pwm1, frame.pwm2), status, frame.rx_errors,
                            frame.last_cmd_sequence)


class DeviceTimeline:
    """Device samples onto the graph's plant-step grid: step = the MCU's microseconds over
    the plant period, continuing without going back when the device reboots (its clock
    restarts) and counting host time meanwhile. Encoder counts become angles exactly as
    in sim mode: ``(counts + counts(home)) * rad_per_count`` through the same
    :class:`~twolink_core.model.encoder.Encoder` (its windowed velocity included)."""

    def __init__(self, encoder, home_position_rad: tuple[float, float],
                 plant_period_ns: int) -> None:
        self.encoder = encoder
        self.period_ns = plant_period_ns
        rpc = encoder.params.rad_per_count
        self.home_counts = tuple(kernel.encoder_counts(q, rpc) for q in home_position_rad)
        self._boot: int | None = None
        self._first_us = 0
        self._last_us = 0
        self._base_step = 0
        self._last_step = -1
        self._last_host_s = 0.0

    def restart(self) -> None:
        """The next sample is step 0 again (the graph's time starts at the start gate)."""
        self._boot = None
        self._base_step = 0
        self._last_step = -1
        self.encoder.reset()

    def rehome(self, counts: tuple[int, int], home_position_rad) -> None:
        """The arm is at ``home_position_rad`` now: offset the counts to it."""
        rpc = self.encoder.params.rad_per_count
        self.home_counts = tuple(kernel.encoder_counts(q, rpc) - c
                                 for q, c in zip(home_position_rad, counts))

    def stamp_ns_of(self, t_us: int) -> int | None:
        """The graph stamp of a device time (u32 microseconds, as TERMS carry it) near the
        newest sample placed; None before the first."""
        if self._boot is None:
            return None
        delta = ((t_us - self._last_us) + (1 << 31)) % (1 << 32) - (1 << 31)
        step = self._base_step + (self._last_us + delta - self._first_us) * 1000 \
            // self.period_ns
        return step * self.period_ns

    def device_time_us(self, stamp_ns: int) -> int | None:
        """The device time (u32 microseconds) of a graph stamp on this boot's timeline,
        or None before the first sample placed or for a stamp before this boot."""
        if self._boot is None:
            return None
        step = stamp_ns // self.period_ns - self._base_step
        if step < 0:
            return None
        return (self._first_us + step * self.period_ns // 1000) & 0xFFFFFFFF

    def place(self, sample: DeviceSample, boot_id: int, host_s: float
              ) -> tuple[int, tuple[float, float], tuple[float, float]] | None:
        """(stamp_ns, position, velocity) of a sample, or None for one that is not newer
        than the last."""
        if boot_id != self._boot:
            elapsed = int((host_s - self._last_host_s) * 1e9 // self.period_ns)
            self._base_step = self._last_step + max(1, elapsed) if self._boot else 0
            self._first_us = sample.mcu_time_us
            self._boot = boot_id
            self.encoder.reset()
        step = self._base_step + (sample.mcu_time_us - self._first_us) * 1000 // self.period_ns
        if step <= self._last_step:
            return None
        self._last_step, self._last_host_s = step, host_s
        self._last_us = sample.mcu_time_us
        q, qd = self.encoder.measure_counts(sample.counts[0] + self.home_counts[0],
                                            sample.counts[1] + self.home_counts[1], step)
        return step * self.period_ns, q, qd
