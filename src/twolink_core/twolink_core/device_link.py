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

from twolink_core import device_protocol as proto
from twolink_core import kernel
from twolink_core.config import Config
from twolink_core.config import spec
from twolink_core.errors import InputError
from twolink_core.errors import ParameterError
from twolink_core.trajectory import REST_POSE_RAD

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
        self.reference_lost = False
        self.reader = proto.FrameReader()
        self._sequence = 0
        self._last_hello = -1e9
        self._want_active = False
        self.events: list[str] = []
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
        """HELLO again while the device has not answered (it may have missed it)."""
        if self.state is LinkState.HANDSHAKING and \
                now_s - self._last_hello >= self.hello_interval_s:
            self._last_hello = now_s
            return self._frame(proto.MsgType.HELLO, schema_hash=proto.SCHEMA_HASH)
        return b''

    def activate(self) -> bytes:
        """ENABLE, unless the encoder reference is lost (then nothing is sent)."""
        if self.reference_lost or self.state in (LinkState.DISCONNECTED,
                                                 LinkState.HANDSHAKING):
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
        """CMD with the integer duties (:func:`twolink_core.motor.pwm_to_duty`)."""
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
            self.events.append(f'fault: device disarmed ({why or "disabled"})')
        return DeviceSample(self._time(frame.mcu_time_us),
                            (self._counts[0](frame.counts1), self._counts[1](frame.counts2)),
                            (frame.pwm1, frame.pwm2), status, frame.rx_errors,
                            frame.last_cmd_sequence)


class DeviceTimeline:
    """Device samples onto the graph's plant-step grid: step = the MCU's microseconds over
    the plant period, continuing without going back when the device reboots (its clock
    restarts) and counting host time meanwhile. Encoder counts become angles exactly as
    in sim mode: ``(counts + counts(home)) * rad_per_count`` through the same
    :class:`~twolink_core.encoder.Encoder` (its windowed velocity included)."""

    def __init__(self, encoder, home_position_rad: tuple[float, float],
                 plant_period_ns: int) -> None:
        self.encoder = encoder
        self.period_ns = plant_period_ns
        rpc = encoder.params.rad_per_count
        self.home_counts = tuple(kernel.encoder_counts(q, rpc) for q in home_position_rad)
        self._boot: int | None = None
        self._first_us = 0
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
        q, qd = self.encoder.measure_counts(sample.counts[0] + self.home_counts[0],
                                            sample.counts[1] + self.home_counts[1], step)
        return step * self.period_ns, q, qd
