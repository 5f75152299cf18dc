"""The driver bridge's serial backend (``driver.backend: serial``): the real arm's
microcontroller, or ``twolink mcu-sim``, instead of the plant node.

From each STATE it publishes ``encoder/joint_states`` (the counts as angles and windowed
velocity, exactly as sim mode computes them), ``joint_states`` (the same measured state:
with hardware there is no other truth, as a joint_state_broadcaster publishes it),
``/clock`` (the device's time on the plant-step grid, so trajectory, recorder and
analysis run unchanged) and ``joint{1,2}/voltage`` (the bridge voltage of the PWM the
device applied). The controller's PWM goes out as CMD once both joints' commands of a
sample are in. Services: ``~/start`` (with ``driver.autostart`` false: publish from now on,
the graph's time starting at 0), ``~/enable`` (clear a latched fault and arm) and
``~/rehome`` (the arm is at ``driver.home_position_rad`` now); a ``<node>: device`` task in
the node's ``/diagnostics``.

With ``controller.location`` device the controller node sends the control law's rows on
``controller/device_config``; from the first such message this backend closes the loop on
the device: it adds the encoder's section, configures the device
(:meth:`SerialDevice.set_loop`), streams every ``reference`` point to it in device time,
ignores ``joint{1,2}/pwm`` and publishes what the device reports on ``device/terms``
(stamped like the samples) for the controller node to republish. With the loop on the
host and ``driver.report_applied``, ``device/terms`` carries the voltage of the duty each
STATE says the device applied, the law's parts NaN.
"""
from __future__ import annotations

import time

from rclpy.clock import Clock
from rclpy.clock import ClockType
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from twolink_core import interfaces
from twolink_core.device.link import FAULT_EVENT
from twolink_core.device.link import DeviceTimeline
from twolink_core.device.link import LinkState
from twolink_core.device.loop_setup import encoder_section
from twolink_core.device.loop_setup import pack_applied
from twolink_core.device.loop_setup import pack_terms
from twolink_core.device.loop_setup import unpack_law
from twolink_core.device.protocol import Status
from twolink_core.errors import InputError
from twolink_core.errors import ParameterError
from twolink_core.graph.health import ERROR
from twolink_core.graph.health import OK
from twolink_core.graph.health import WARN
from twolink_core.model.motor import duty_to_voltage
from twolink_core.model.motor import pwm_to_duty
from twolink_core.wire.cdr import encode_clock
from twolink_hardware.serial_device import SerialDevice
from twolink_ros import qos
from twolink_ros.messages import MessageError
from twolink_ros.messages import joint_state_bytes
from twolink_ros.messages import parse_joint_state
from twolink_ros.node_support import LiveFeed

#: how soon a device fault is on /diagnostics [s]
FAULT_REPORT_S = 0.02


class SerialBackend:
    """Publishers, services and the :class:`SerialDevice` of a serial driver bridge."""

    def __init__(self, node, config, encoder, driver, timing, encoder_pub, publish_voltage,
                 answers, diagnostics, warn) -> None:
        self.node = node
        self.config = config
        self.driver = driver
        self.timing = timing
        self._publish_voltage = publish_voltage
        self._answers = answers
        self.timeline = DeviceTimeline(encoder, config.home_position_rad,
                                       timing.plant_period_ns)
        self._state_pub = node.create_counted_publisher(JointState, interfaces.JOINT_STATES,
                                                        qos.LOOP)
        self._enc_pub = encoder_pub
        self._live = LiveFeed(node, timing, {interfaces.JOINT_STATES: JointState})
        self._clock_pub = node.create_counted_publisher(ClockMsg, interfaces.CLOCK, qos.CLOCK)
        self._pending: dict[int, int] = {}
        self._last_counts = (0, 0)
        self._last_sample = None
        self._fatal = ''
        self._started = config.autostart
        self.device = SerialDevice(config, timing.plant_rate_hz, timing.command_timeout_s,
                                   self._on_sample,
                                   self._on_event, self._on_fatal, self._on_link_lost,
                                   alive=node.context.ok, on_terms=self._on_terms)
        self.encoder = encoder
        self._warn = warn
        #: the device loop's rows from the controller node and its watchdog [ms]; the
        #: encoder's section is added at every send (it changes at a re-home)
        self._law: tuple[list, int] | None = None
        self._placed: dict[int, int] = {}             # device u32 us -> graph stamp
        self._terms_pub = node.create_counted_publisher(
            Float64MultiArray, interfaces.DEVICE_TERMS, qos.LOOP)
        node.create_subscription(Float64MultiArray, interfaces.DEVICE_CONFIG,
                                 self._on_device_config, qos.LATCHED)
        node.create_subscription(JointState, interfaces.REFERENCE, self._on_reference,
                                 qos.LOOP, raw=True)
        node.create_service(Trigger, '~/start', self._srv_start)
        node.create_service(Trigger, '~/enable', self._srv_enable)
        node.create_service(Trigger, '~/rehome', self._srv_rehome)
        diagnostics.add_task('device', self._device_status, hardware_id=config.port)
        # a fault is published within FAULT_REPORT_S, from the executor's thread (the
        # /diagnostics timer's; the EventsExecutor takes no guard conditions)
        self._fault_reported = 0
        node.create_timer(FAULT_REPORT_S, lambda: self._report_fault(diagnostics),
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        #: the device faults seen (disarmed by its watchdog or e-stop), in /diagnostics as
        #: ``faults``: a program that re-arms after a watchdog trip counts them there
        self._faults = 0
        self.device.configure()
        # Ctrl-C shuts the context down before the node is destroyed: stop the device
        # thread first, so it never publishes through a dead context
        node.context.on_shutdown(self.device.stop)
        self.device.start()

    # -- device thread --------------------------------------------------------------
    def _on_sample(self, sample, boot_id) -> None:
        if not self._started:
            return                    # configured, waiting at the start gate
        placed = self.timeline.place(sample, boot_id, time.monotonic())
        if placed is None or not self.node.context.ok():
            return                    # not newer, or shutting down (publishers are gone)
        stamp, q, qd = placed
        self._last_counts, self._last_sample = sample.counts, sample
        self._placed[sample.mcu_time_us & 0xFFFFFFFF] = stamp
        if len(self._placed) > 64:
            del self._placed[next(iter(self._placed))]
        self._clock_pub.publish(encode_clock(stamp))
        state = joint_state_bytes(stamp, q, qd)
        self._state_pub.publish(state)
        self._live.offer(interfaces.JOINT_STATES, stamp, state)
        self._enc_pub.publish(state)
        if self.timing.is_control_step(stamp // self.timing.plant_period_ns):
            self._answers.sample_sent(time.monotonic())
        volts = tuple(duty_to_voltage(duty, self.driver) for duty in sample.pwm)
        for j in (0, 1):
            self._publish_voltage(j, volts[j])
        if self._law is None and self.config.report_applied:
            # the loop on the host: what the device applied at this tick, stamped, for a
            # reader that pairs it with the samples (the identification's record: the
            # command it sent is not what a late or lost CMD left the motor with)
            msg = Float64MultiArray()
            msg.data = pack_applied(stamp, volts)
            self._terms_pub.publish(msg)

    def _on_terms(self, terms, boot_id) -> None:
        """TERMS of the device loop -> ``device/terms``, stamped like their samples."""
        if not self._started or not self.node.context.ok():
            return
        for t in terms:
            stamp = self._placed.get(t.mcu_time_us)
            if stamp is None:
                continue                  # its STATE was not placed (not newer, or before start)
            ref = self.timeline.stamp_ns_of(t.ref_time_us) if t.ref_time_us else -1
            msg = Float64MultiArray()
            msg.data = pack_terms(stamp, t, -1 if ref is None else ref)
            self._terms_pub.publish(msg)

    # -- executor thread: the device loop --------------------------------------------
    def _on_device_config(self, msg) -> None:
        try:
            law = unpack_law(msg.data)
            sections = law[0] + [self._encoder_section()]
        except (InputError, ParameterError) as err:
            self.node.get_logger().error(f'device loop: {err}; the device keeps what it had')
            return
        if self._law is None:
            self.node.get_logger().info('controller.location device: the device closes the '
                                        'loop; commands on joint{1,2}/pwm are ignored')
        self._law = law
        self.device.set_loop(sections, law[1])

    def _encoder_section(self):
        return encoder_section(self.encoder.params.rad_per_count, self.timeline.home_counts,
                               self.encoder.window_steps, self.timing.plant_period_s)

    def _on_reference(self, raw: bytes) -> None:
        if self._law is None:
            return                          # the host's controller takes the references
        try:
            stamp, v = parse_joint_state(raw, optional=('effort',))
        except MessageError as err:
            self._warn.reject(interfaces.REFERENCE, err)
            return
        t_us = self.timeline.device_time_us(stamp)
        if t_us is not None:
            self.device.reference(t_us, v['position'], v['velocity'],
                                  v['effort'] or (0.0, 0.0))

    def _on_event(self, level: str, text: str) -> None:
        log = self.node.get_logger()       # one call site per severity (rclpy's rule)
        if level == 'error':
            log.error(f'device: {text}')
        elif level == 'warn':
            log.warning(f'device: {text}')
        else:
            log.info(f'device: {text}')
        if text.startswith(FAULT_EVENT) and self.node.context.ok():
            self._faults += 1

    def _report_fault(self, diagnostics) -> None:
        """A new device fault on /diagnostics at once, not at the next second
        (diagnostic_updater's force_update): a program that drives the arm from elsewhere
        learns within milliseconds that the device stopped."""
        if self._faults != self._fault_reported:
            self._fault_reported = self._faults
            diagnostics.publish()

    def _on_fatal(self, text: str) -> None:
        self._fatal = text
        self.node.get_logger().error(f'device: {text}; not driving (restart to retry)')

    def _on_link_lost(self) -> None:
        if self._law is not None:
            return        # the device drives on its queued points until its own watchdog
        for j in (0, 1):
            self._publish_voltage(j, 0.0)     # the device's watchdog zeroes its PWM

    # -- executor thread --------------------------------------------------------------
    def command(self, joint: int, pwm_counts: float) -> None:
        """One joint's PWM; the CMD goes out when both joints have one (ignored while
        the device closes the loop)."""
        if self._law is not None:
            return
        self._pending[joint] = pwm_to_duty(pwm_counts, self.driver)
        self._answers.command(joint, time.monotonic())
        if len(self._pending) == 2:
            self.device.command(self._pending[0], self._pending[1])
            self._pending.clear()

    def _srv_start(self, request, response):
        if not self._started:
            self.timeline.restart()
            self._started = True
        response.success = True
        response.message = 'started'
        return response

    def _srv_enable(self, request, response):
        message = self.device.enable()
        response.success = message == 'enable sent'
        response.message = message
        return response

    def _srv_rehome(self, request, response):
        self.timeline.rehome(self._last_counts, self.config.home_position_rad)
        self.device.rehome()
        if self._law is not None:           # the device measures from the new home too
            self.device.set_loop(self._law[0] + [self._encoder_section()], self._law[1])
        response.success = True
        response.message = (f'counts {self._last_counts} are now '
                            f'{self.config.home_position_rad} rad; call ~/enable to drive')
        return response

    def _device_status(self) -> tuple[int, str, dict]:
        """The ``<node>: device`` task of the node's /diagnostics: the link and the MCU."""
        link = self.device.link
        sample = self._last_sample
        if self._fatal or link.reference_lost:
            level, text = ERROR, self._fatal or 'encoder reference lost'
        elif link.state is LinkState.ACTIVE:
            level, text = OK, 'active'
        elif sample is not None and sample.status:
            level, text = ERROR, f'latched: {sample.status!r}'
        else:
            level, text = WARN, link.state.value
        if level == OK and sample is not None and sample.status & Status.UNDERRUN:
            level, text = WARN, 'device loop: reference underrun, holding the last point'
        if link.loop is not None and link.loop.state == 'refused':
            level, text = ERROR, link.loop.refusal
        values = {'state': link.state.value,
                  'location': 'device' if link.device_loop else 'host',
                  'boot_id': f'{link.boot_id:08x}' if link.boot_id is not None else '',
                  'firmware': link.info.firmware_id if link.info else '',
                  'frames_rejected': str(link.reader.rejected),
                  'frames_accepted': str(link.reader.accepted),
                  'device_rx_errors': str(sample.rx_errors if sample else 0),
                  'reconnects': str(self.device.reconnects),
                  'cycles_resent': str(self.device.resent),
                  'status_bits': str(int(sample.status) if sample else 0),
                  'faults': str(self._faults),
                  'last_fault_bits': str(int(link.last_fault))}
        return level, text, values

    def close(self) -> None:
        self.device.stop()
        self.node.get_logger().info(
            f'device stats: frames_accepted={self.device.link.reader.accepted} '
            f'frames_rejected={self.device.link.reader.rejected} '
            f'cycles_resent={self.device.resent} reconnects={self.device.reconnects}')
