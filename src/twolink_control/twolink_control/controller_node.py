"""Controller node: per-joint PID + friction compensator (+ optional model feedforward).

Subscribes ``encoder/joint_states`` and ``reference`` (sensor_msgs/JointState; the
reference carries acceleration in ``effort``); publishes ``joint{1,2}/pwm``
(std_msgs/Float64, counts) and ``controller/terms`` (std_msgs/Float64MultiArray: the
command's parts in volts); with the momentum observer ``external_torque_estimate`` and
``tip_wrench_estimate``, and in mode admittance ``admittance/reference`` and
``admittance/wrench`` (what the virtual system admitted and took). It never sees the
plant's truth.

At each control step (encoder stamp on the control grid) it waits for the reference of
the latest trajectory step at or before that stamp, then computes
(:class:`~twolink_core.control.sampling.ReferenceBuffer`). Realtime: it takes only the newest
encoder sample (a backlog is skipped), uses the real interval since the previous sample
and restarts cleanly after a gap longer than ``timing.command_timeout_s``
(:class:`~twolink_core.control.sampling.SampleClock`), and never waits for a reference: it
takes the newest one at or before the sample (at most a trajectory step older than the
one lockstep would use). Gains, compensator and ``controller.mode`` can be changed while it runs;
invalid values are refused with the reason. Parameters: ``robot.*``, ``timing.*``
(read-only), ``controller.*``.

``controller.location: device`` (with the bridge's serial backend): the microcontroller
runs this law. The node then computes nothing: it publishes the law's rows on
``controller/device_config`` (latched; again at every parameter change, which the device
takes at its next tick with the integrals kept) and republishes what the device reports
on ``device/terms`` as ``controller/terms`` and ``joint{1,2}/pwm``, warning while the
device holds for want of reference points (the host fell behind ``trajectory.lead_s``).
"""
from __future__ import annotations

import time

from geometry_msgs.msg import WrenchStamped
from rclpy.clock import Clock
from rclpy.clock import ClockType
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_msgs.msg import Float64MultiArray

from twolink_core import interfaces
from twolink_core.control.controller import ArmController
from twolink_core.control.observer import tip_force_estimate
from twolink_core.control.sampling import ReferenceBuffer
from twolink_core.control.sampling import SampleClock
from twolink_core.control.tip_path import BASE_FRAME
from twolink_core.control.trajectory import ReferenceSample
from twolink_core.device.loop_setup import law_sections
from twolink_core.device.loop_setup import pack_law
from twolink_core.device.loop_setup import unpack_terms
from twolink_core.device.protocol import TermsFlags
from twolink_core.errors import InputError
from twolink_core.graph.health import OK
from twolink_core.loop import kernel
from twolink_core.loop.codes import ADMITTANCE
from twolink_core.parameter_file import NODE_SECTIONS
from twolink_core.timing.rates import NS_PER_S
from twolink_core.wire.cdr import Float64MultiArrayEncoder
from twolink_core.wire.cdr import encode_float64
from twolink_ros import qos
from twolink_ros.messages import joint_state_bytes
from twolink_ros.messages import parse_joint_state
from twolink_ros.node_support import CountingNode
from twolink_ros.node_support import LiveFeed
from twolink_ros.node_support import NodeDiagnostics
from twolink_ros.node_support import StampedInput
from twolink_ros.node_support import Throttled
from twolink_ros.parameters import ConfigParameters
from twolink_ros.process import raise_process_priority
from twolink_ros.process import run_node


class ControllerNode(CountingNode):
    """Thin ROS wrapper around :class:`twolink_core.control.controller.ArmController`."""

    def __init__(self) -> None:
        super().__init__(interfaces.CONTROLLER_NODE)
        self._params = ConfigParameters(self, NODE_SECTIONS[interfaces.CONTROLLER_NODE],
                                        on_change=self._on_params,
                                        read_only=('robot', 'timing'),
                                        node_kind=interfaces.CONTROLLER_NODE)
        cfg = self._params.configs
        self.timing = cfg['timing']
        realtime = self.timing.mode == 'realtime'
        self.controller = ArmController(cfg['controller'], cfg['robot'],
                                        self.timing.control_period_s)
        self._warn = Throttled(self)
        self._diagnostics = NodeDiagnostics(self, self._warn, self._status, self._published)
        self._pwm_pubs = [self.create_counted_publisher(Float64, t, qos.LOOP)
                          for t in interfaces.PWM]
        self._terms_pub = self.create_counted_publisher(
            Float64MultiArray, interfaces.CONTROLLER_TERMS, qos.LOOP)
        self._live = LiveFeed(self, self.timing, {interfaces.CONTROLLER_TERMS: Float64MultiArray,
                                                  **{t: Float64 for t in interfaces.PWM}})
        # the momentum observer's estimates (controller.observer_gain_per_s > 0): made at
        # start-up, or when a parameter change turns the observer on
        self._estimate_pubs = None
        if cfg['controller'].observer_gain_per_s > 0.0:
            self._estimate_pubs = self._make_estimate_pubs()
        self._links_m = (cfg['robot'].arm.link1_length_m, cfg['robot'].arm.link2_length_m)
        # mode admittance's admitted reference and the force it took: made at start-up
        # (so that a reader matches before the first sample), or when the mode turns to it
        self._admittance_pubs = None
        if cfg['controller'].mode == ADMITTANCE:
            self._admittance_pubs = self._make_admittance_pubs()
        self._on_device = cfg['controller'].location == 'device'
        if self._on_device:
            self._law_pub = self.create_publisher(Float64MultiArray, interfaces.DEVICE_CONFIG,
                                                  qos.LATCHED)
            self.create_subscription(Float64MultiArray, interfaces.DEVICE_TERMS,
                                     self._on_device_terms, qos.LOOP)
            self._publish_law()
        else:
            # realtime: only the newest encoder sample matters; a backlog is skipped
            self.create_subscription(JointState, interfaces.ENCODER_STATES, self._on_encoder,
                                     qos.loop_input(self.timing.mode), raw=True)
            self.create_subscription(JointState, interfaces.REFERENCE, self._on_reference,
                                     qos.LOOP, raw=True)
        self._refs = ReferenceBuffer(self.timing)
        self._changed = False
        self._sample_clock = SampleClock(self.timing, max_gap_s=self.timing.command_timeout_s)
        #: lockstep: a sample waits for its own reference (up to the watchdog's patience);
        #: realtime: it never waits, it takes the newest reference at or before it
        self._realtime = realtime
        self._reference_wait_s = self.timing.lockstep_timeout_s
        self._pending = None            # (stamp, q, qd, since)
        self._fresh = True              # the next sample is the first from a clean state
        period = self.timing.plant_period_ns
        ref_period = period * self.timing.trajectory_divisor
        self._encoder = StampedInput(self, interfaces.ENCODER_STATES, self._warn, period,
                                     max_gap_steps=self.timing.max_gap_steps(period))
        self._reference = StampedInput(self, interfaces.REFERENCE, self._warn, ref_period,
                                       max_gap_steps=self.timing.max_gap_steps(ref_period))
        names = interfaces.CONTROLLER_TERM_NAMES
        self._terms = Float64MultiArrayEncoder(
            [('term:' + ','.join(names), len(names), 2 * len(names)),
             ('joint:' + ','.join(interfaces.JOINT_NAMES), 2, 2)], 2 * len(names))
        self.create_timer(min(0.01, self._reference_wait_s), self._check_reference_timeout,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        if self.timing.mode == 'realtime':        # the control path, just below the plant
            raise_process_priority(self, self.timing.realtime_priority - 10)
        where = ' on the device' if self._on_device else ''
        self.get_logger().info(f'controller mode {cfg["controller"].mode}, '
                               f'{self.timing.control_rate_hz:g} Hz{where}')

    def _on_params(self, configs) -> None:
        self.controller.set_config(configs['controller'])
        self._changed = True           # the next sample says when the change took effect
        if self._on_device:
            self._publish_law()

    # -- controller.location device ---------------------------------------------------
    def _publish_law(self) -> None:
        cfg = self._params.configs
        # the bridge scale the device divides by too (kernel.control_joint's pwm)
        self._volts_per_count = kernel.control_row(cfg['controller'], cfg['robot'])[
            kernel.C_VOLTS_PER_COUNT]
        msg = Float64MultiArray()
        msg.data = pack_law(law_sections(cfg['controller'], cfg['robot']),
                            int(round(cfg['controller'].device_watchdog_s * 1000.0)))
        self._law_pub.publish(msg)

    def _on_device_terms(self, msg: Float64MultiArray) -> None:
        try:
            stamp, flags, _, values = unpack_terms(msg.data)
        except InputError as err:
            self._warn.reject(interfaces.DEVICE_TERMS, err)
            return
        if flags & TermsFlags.UNDERRUN:
            self._warn.warn('underrun', 'the device holds the last reference point: '
                            'reference underrun (the host fell behind trajectory.lead_s)')
        if flags & TermsFlags.NO_REFERENCE:
            self._warn.warn('noref', 'the device has no reference point yet: 0 output')
        terms = []
        for name in interfaces.CONTROLLER_TERM_NAMES:
            terms.extend(values[name])
        self._publish_outputs(stamp, terms, [v / self._volts_per_count
                                             for v in values['voltage']])

    def _on_reference(self, msg: bytes) -> None:
        got = self._reference.accept(lambda: parse_joint_state(msg, optional=('effort',)))
        if got is None:
            return
        verdict, stamp, v = got
        if verdict == 'restart':
            self._refs.clear()                         # time went back: plant restarted
        self._refs.add(stamp, ReferenceSample(stamp / NS_PER_S, v['position'], v['velocity'],
                                              v['effort'] or (0.0, 0.0)))
        if self._pending is not None and self._refs.ready(self._pending[0]):
            stamp_p, q, qd, _ = self._pending
            self._pending = None
            self._compute(stamp_p, q, qd)

    def _on_encoder(self, msg: bytes) -> None:
        got = self._encoder.accept(lambda: parse_joint_state(msg))
        if got is None:
            return
        verdict, stamp, v = got
        if verdict == 'restart':
            self._warn.warn('jump', 'encoder time went back: plant restarted, resetting')
            self._restart()
            self._refs.drop_after(stamp)   # references of the old timeline no longer apply
        if not self.timing.is_control_step(stamp // self.timing.plant_period_ns):
            return
        if self._refs.ready(stamp) or (self._realtime and self._refs.latest() is not None):
            self._compute(stamp, v['position'], v['velocity'])
        else:
            # a newer sample replaces one still waiting, but not its wait: a reference
            # that never comes is then reported after the timeout, however fast
            # samples come (a restarted controller fed by a plant that steps on)
            since = self._pending[3] if self._pending is not None else time.monotonic()
            self._pending = (stamp, v['position'], v['velocity'], since)

    def _restart(self) -> None:
        self.controller.reset()
        self._sample_clock.reset()
        self._fresh = True
        self._pending = None

    def _check_reference_timeout(self) -> None:
        if self._pending is None:
            return
        stamp, q, qd, since = self._pending
        if time.monotonic() - since > self._reference_wait_s:
            self._pending = None
            if self._refs.latest() is None:
                self._warn.warn('noref', f'no {interfaces.REFERENCE} yet: holding')
                return
            self._warn.warn('lateref', f'{interfaces.REFERENCE} late: using the last one')
            self._compute(stamp, q, qd, use_latest=True)

    def _compute(self, stamp: int, q, qd, use_latest: bool = False) -> None:
        ref = self._refs.latest() if use_latest else self._refs.for_sample(stamp)
        if ref is None:
            ref = self._refs.latest()
        step = self._sample_clock.interval(stamp)
        if step.restart:
            self._warn.warn('gap', f'{step.missed} control samples missed '
                            f'({step.missed * self.timing.control_period_s:.3f} s): '
                            'restarting from a clean state')
            self.controller.reset()
            self._fresh = True
        out = self.controller.update(ref.position, ref.velocity, ref.acceleration, q, qd,
                                     dt_s=step.dt_s)
        if self._changed:
            self._changed = False
            self.get_logger().info(f'controller parameters changed: in force from the '
                                   f'control sample at {stamp} ns (mode '
                                   f'{self.controller.config.mode})')
        if self._fresh:
            self._fresh = False
            terms = ', '.join(f'{name}={getattr(out, name)!r}' for name in (
                'error', 'p', 'i', 'd', 'friction', 'feedforward', 'voltage'))
            self.get_logger().info(f'first control sample from a clean state at {stamp} ns '
                                   f'(integral from 0, derivative on the measured '
                                   f'velocity): {terms}')
        # the terms before the commands: a command answered (the plant's next step, or
        # its plant/idle at the end) then means this sample's terms are out too
        terms = []
        for name in interfaces.CONTROLLER_TERM_NAMES:
            terms.extend(getattr(out, name))
        if self.controller.admittance is not None:
            self._publish_admittance(stamp, self.controller.admittance)
        self._publish_outputs(stamp, terms, out.pwm)
        observer = self.controller.observer
        if observer is not None and observer.ready:
            self._publish_estimate(stamp - observer.delay_samples * self._sample_clock.period_ns,
                                   observer)

    def _make_pubs(self, joint_topic: str, wrench_topic: str) -> tuple:
        """A JointState and a WrenchStamped writer (the estimate's, the admittance's)."""
        return (self.create_counted_publisher(JointState, joint_topic, qos.LOOP),
                self.create_counted_publisher(WrenchStamped, wrench_topic, qos.LOOP))

    def _make_estimate_pubs(self) -> tuple:
        return self._make_pubs(interfaces.EXTERNAL_TORQUE_ESTIMATE,
                               interfaces.TIP_WRENCH_ESTIMATE)

    def _make_admittance_pubs(self) -> tuple:
        return self._make_pubs(interfaces.ADMITTANCE_REFERENCE, interfaces.ADMITTANCE_WRENCH)

    @staticmethod
    def _publish_pair(pubs: tuple, stamp: int, q, qd, tau, force) -> None:
        """``q``, ``qd`` and the joint torques ``tau`` on the JointState writer, the tip
        ``force`` (x, y in base_link; None: no message) on the WrenchStamped one."""
        pubs[0].publish(joint_state_bytes(stamp, q, qd, tau))
        if force is None:
            return
        msg = WrenchStamped()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, NS_PER_S)
        msg.header.frame_id = BASE_FRAME
        msg.wrench.force.x, msg.wrench.force.y = force
        pubs[1].publish(msg)

    def _publish_estimate(self, stamp: int, observer) -> None:
        """The observer's external torques and tip force, stamped with the sample they
        are at (half its window back)."""
        if self._estimate_pubs is None:
            self._estimate_pubs = self._make_estimate_pubs()
        tau = observer.estimate
        self._publish_pair(self._estimate_pubs, stamp, observer.at_q, observer.at_qd, tau,
                           tip_force_estimate(*observer.at_q, *self._links_m, tau))

    def _publish_admittance(self, stamp: int, admittance) -> None:
        """The sample's admitted reference with the joint torques the virtual system
        took, and the tip force it took (before the commands, as the terms)."""
        if self._admittance_pubs is None:
            self._admittance_pubs = self._make_admittance_pubs()
        q, qd, _ = admittance.admitted
        self._publish_pair(self._admittance_pubs, stamp, q, qd, admittance.taken_nm,
                           admittance.force_n)

    def _publish_outputs(self, stamp: int, terms: list, pwm) -> None:
        """The sample's terms, then its PWM commands (and their live-feed copies)."""
        data = self._terms.encode(terms)
        self._terms_pub.publish(data)
        self._live.offer(interfaces.CONTROLLER_TERMS, stamp, data)
        for j in (0, 1):
            data = encode_float64(pwm[j])
            self._pwm_pubs[j].publish(data)
            self._live.offer(interfaces.PWM[j], stamp, data)

    def _status(self) -> tuple[int, str, dict]:
        """``/diagnostics`` output task."""
        where = ' on the device' if self._on_device else ''
        return OK, f'controller {self._params.configs["controller"].mode}{where}', {}


def main(args=None) -> int:
    return run_node(ControllerNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
