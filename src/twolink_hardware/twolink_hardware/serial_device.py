"""The serial driver bridge's I/O thread: connect (with backoff), handshake, stream STATE
in, CMD out, reconnect after an unplug. Protocol decisions are the core's
:class:`~twolink_core.device.link.DeviceLink`; this class owns the port and the thread.

Cycle: every STATE the device streams is answered by one CMD. The controller's command
goes out as soon as it arrives (:meth:`SerialDevice.command`); for a STATE whose cycle had
none (the controller missed a sample), the I/O thread resends the last command, as a
ros2_control hardware component writes every cycle, and after ``hold_s`` without a fresh
one it sends 0 (the sim bridge's command watchdog). So the device's 50 ms watchdog
guards the link and this process, not the controller's sample-to-sample jitter.

With the loop on the device (:meth:`SerialDevice.set_loop`, ``controller.location``
device) the device's own controller drives: CMD carries no command, only keeps the link
alive (one a STATE, as before), the host streams REF points (:meth:`reference`) and
TERMS come back (``on_terms``); the device is armed as soon as it has taken its
configuration (:class:`~twolink_core.device.loop_setup.DeviceLoopSetup`), again after every
handshake.

Activation policy: the device is armed with the first controller command after the first
handshake (ENABLE goes out just before that CMD, so the 50 ms watchdog starts when
commands flow, not at start-up). After a reconnection to the same boot id, the next
command clears the watchdog latch the link loss caused and arms again (the host saw the
outage; the controller restarts after a gap). A latched device fault seen on a live
link (watchdog after a host stall, e-stop) stays until :meth:`SerialDevice.enable`; a
reset device (new boot id) stays until :meth:`SerialDevice.rehome` and then ``enable``.
"""
from __future__ import annotations

from collections.abc import Callable
import threading
import time
import traceback

from twolink_core.device.link import Backoff
from twolink_core.device.link import DeviceBackendConfig
from twolink_core.device.link import DeviceLink
from twolink_core.device.link import DeviceSample
from twolink_core.device.link import HandshakeError
from twolink_core.device.link import LinkState
from twolink_core.errors import StartupError
from twolink_hardware.serial_port import SerialPort
from twolink_hardware.serial_port import Unplugged

#: silence this long from a configured device means it rebooted or hung: handshake again
STATE_SILENCE_S = 0.25


class SerialDevice:
    """One device on a serial port, served by a background thread."""

    def __init__(self, config: DeviceBackendConfig, stream_rate_hz: float, hold_s: float,
                 on_sample: Callable[[DeviceSample, int], None],
                 on_event: Callable[[str, str], None],
                 on_fatal: Callable[[str], None],
                 on_link_lost: Callable[[], None],
                 alive: Callable[[], bool] = lambda: True,
                 on_terms: Callable[[list, int], None] | None = None) -> None:
        self.config = config
        self.stream_rate_hz = stream_rate_hz
        self.hold_s = hold_s
        self._last_command: tuple[int, int, float] | None = None
        self._commanded_since_state = False
        self.resent = 0
        self.zeroed = 0
        self.link = DeviceLink()
        self._on_sample, self._on_event = on_sample, on_event
        self._on_fatal, self._on_link_lost = on_fatal, on_link_lost
        self._on_terms = on_terms or (lambda terms, boot: None)
        self._alive = alive
        self._port: SerialPort | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._backoff = Backoff(max_s=config.reconnect_max_s)
        self._thread = threading.Thread(target=self._run, name='serial-device', daemon=True)
        self._arm_with: str | None = 'enable'      # what the next command arms with
        self._resume_boot: int | None = None
        self.reconnects = 0
        self.last_sample_s = 0.0

    # -- called from the node's executor thread ---------------------------------------
    def configure(self, timeout_s: float = 5.0) -> None:
        """Open the port and handshake on the caller's thread, then activate; a refused
        handshake or no answer within ``timeout_s`` is a :class:`StartupError`."""
        deadline = time.monotonic() + timeout_s
        while self._port is None:
            if time.monotonic() > deadline:
                raise StartupError(f'driver.port {self.config.port}: cannot open the device')
            self._connect()
        while self.link.state is LinkState.HANDSHAKING:
            if time.monotonic() > deadline:
                raise StartupError(f'driver.port {self.config.port}: no HELLO_ACK within '
                                   f'{timeout_s:g} s (is it a twolink device?)')
            try:
                data = self._port.read(0.01)
                self.link.receive(data)
            except HandshakeError as err:
                raise StartupError(f'driver.port {self.config.port}: {err}') from None
            except Unplugged as err:
                raise StartupError(str(err)) from None
            with self._lock:
                self._write(self.link.poll(time.monotonic()))
        if abs(self.link.info.stream_rate_hz - self.stream_rate_hz) > 1e-6:
            raise StartupError(f'driver.port {self.config.port}: the device streams at '
                               f'{self.link.info.stream_rate_hz} Hz, timing.plant_rate_hz is '
                               f'{self.stream_rate_hz:g}')
        with self._lock:
            self._after_handshake()
        for text in self.link.take_events():
            self._on_event('info', text)
        self.last_sample_s = time.monotonic()

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        with self._lock:
            if self._port is not None:
                self._write(self.link.deactivate())
                self._port.close()
                self._port = None

    def set_loop(self, sections, watchdog_ms: int) -> None:
        """Close the loop on the device with these CONFIG sections (again with new rows:
        only what changed goes out)."""
        with self._lock:
            self._write(self.link.set_loop(sections, watchdog_ms, time.monotonic()))

    def reference(self, t_us: int, q, qd, qdd) -> None:
        """A reference point for device time ``t_us`` (the device loop)."""
        with self._lock:
            self._write(self.link.reference(t_us, q, qd, qdd))

    def command(self, duty1: int, duty2: int) -> bool:
        """Send a CMD if the link may drive; False otherwise (nothing is sent, and never
        with the loop on the device)."""
        with self._lock:
            if self._port is None or self.link.loop is not None:
                return False
            self._arm()
            if not (self.link.may_drive or self.link.arming):
                return False
            self._last_command = (duty1, duty2, time.monotonic())
            self._commanded_since_state = True
            self._write(self.link.command(duty1, duty2, time.monotonic_ns() // 1000))
            return True

    def _answer_missed_cycle(self, now: float) -> None:
        """A STATE arrived and its cycle had no command: resend the last one (0 once it
        is older than ``hold_s``). Called with the lock held."""
        if self.link.loop is not None:
            if self.link.may_drive:                    # the device drives: a keepalive
                self._write(self.link.command(0, 0, time.monotonic_ns() // 1000))
            return
        if self._commanded_since_state:
            self._commanded_since_state = False
            return
        if self._last_command is None or not self.link.may_drive:
            return
        duty1, duty2, at = self._last_command
        if now - at > self.hold_s:
            if (duty1, duty2) != (0, 0):
                self._on_event('warn', f'no controller command for {self.hold_s:g} s: '
                               'sending 0')
            duty1 = duty2 = 0
            self._last_command = (0, 0, at)
            self.zeroed += 1
        else:
            self.resent += 1
        self._write(self.link.command(duty1, duty2, time.monotonic_ns() // 1000))

    def enable(self) -> str:
        """The user's re-arm: CLEAR_FAULT + ENABLE (refused while the reference is lost)."""
        with self._lock:
            if self.link.reference_lost:
                return 'refused: encoder reference lost, re-home first'
            if self._port is None or self.link.state is LinkState.HANDSHAKING:
                return 'refused: device not connected'
            self._write(self.link.clear_fault())
            return 'enable sent'

    def rehome(self) -> None:
        with self._lock:
            self.link.rehome()

    # -- the I/O thread -----------------------------------------------------------------
    def _write(self, data: bytes) -> None:
        if data and self._port is not None:
            try:
                self._port.write(data)
            except Unplugged:
                pass                              # the reader notices and reconnects

    def _connect(self) -> bool:
        try:
            port = SerialPort(self.config.port, self.config.baudrate)
        except Unplugged as err:
            self._on_event('warn', f'cannot open the device: {err}; retrying')
            self._stop.wait(self._backoff.next_delay())
            return False
        with self._lock:
            self._port = port
            self._write(self.link.connected(time.monotonic()))
        self.last_sample_s = time.monotonic()
        return True

    def _lost(self, why: str) -> None:
        with self._lock:
            if self._port is not None:
                self._port.close()
            self._port = None
            self._resume_boot = self.link.boot_id if self.link.may_drive or \
                self._resume_boot is not None else None
            self.link.disconnected()
        self.reconnects += 1
        meanwhile = 'outputs 0 V' if self.link.loop is None else \
            'the device drives on its queued points until its watchdog'
        self._on_event('warn', f'device lost ({why}): {meanwhile}, reconnecting')
        self._on_link_lost()

    def _arm(self) -> None:
        """Send the pending arming (ENABLE, or CLEAR after a reconnection to the same
        boot) if the link is inactive. Called with the lock held."""
        if self._arm_with is None or self.link.state is not LinkState.INACTIVE:
            return
        arm = self.link.clear_fault() if self._arm_with == 'clear' else self.link.activate()
        self._arm_with = None
        self._write(arm)

    def _arm_device_loop(self) -> None:
        """With the loop on the device: arm once it has its configuration (the first
        command arms in host mode). Called with the lock held."""
        if self.link.device_loop:
            self._arm()

    def _after_handshake(self) -> None:
        boot = self.link.boot_id
        if self.link.reference_lost:
            self._arm_with = None
        elif self._resume_boot is not None and self._resume_boot == boot:
            self._arm_with = 'clear'
        self._resume_boot = None
        self._backoff.reset()

    def _run(self) -> None:
        while not self._stop.is_set():
            if self._port is None and not self._connect():
                continue
            try:
                data = self._port.read(0.002)
            except Unplugged as err:
                self._lost(str(err))
                continue
            now = time.monotonic()
            with self._lock:
                before = self.link.state
                try:
                    samples = self.link.receive(data)
                except HandshakeError as err:
                    self._on_fatal(str(err))
                    return
                if before is LinkState.HANDSHAKING and self.link.state is LinkState.INACTIVE:
                    self._after_handshake()
                self._write(self.link.take_outbox())     # the device loop's configuration
                self._arm_device_loop()
                if samples:
                    self.last_sample_s = now
                    self._answer_missed_cycle(now)
                elif self.link.state not in (LinkState.HANDSHAKING,) and \
                        now - self.last_sample_s > STATE_SILENCE_S:
                    self._write(self.link.connected(now))      # rebooted or hung: HELLO
                    self.last_sample_s = now
                self._write(self.link.poll(now))
                events = self.link.take_events()
                terms = self.link.take_terms()
                boot = self.link.boot_id
            try:
                for text in events:
                    level = 'error' if ('fault' in text or 'lost' in text) else 'info'
                    self._on_event(level, text)
                for sample in samples:
                    self._on_sample(sample, boot)
                if terms:
                    self._on_terms(terms, boot)
            except Exception:                    # a callback's bug must not end the I/O
                if self._stop.is_set() or not self._alive():
                    return                        # shutting down: the node is gone
                traceback.print_exc()
