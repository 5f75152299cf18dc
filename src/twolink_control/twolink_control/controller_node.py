"""Controller node: per-joint PID + friction compensator (+ optional model feedforward).

Subscribes ``encoder/joint_states`` and ``reference`` (sensor_msgs/JointState; the
reference carries acceleration in ``effort``); publishes ``joint{1,2}/pwm``
(std_msgs/Float64, counts) and ``controller/terms`` (std_msgs/Float64MultiArray: the
command's parts in volts). It never sees the plant's truth.

At each control step (encoder stamp on the control grid) it waits for the reference of
the latest trajectory step at or before that stamp, then computes. Gains, compensator and
``controller.mode`` can be changed while it runs; invalid values are refused with the
reason. Parameters: ``robot.*``, ``timing.*`` (read-only), ``controller.*``.
"""
from __future__ import annotations

import time
from collections import deque

from rclpy.clock import Clock
from rclpy.clock import ClockType
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_msgs.msg import Float64MultiArray
from std_msgs.msg import MultiArrayDimension

from twolink_core import interfaces
from twolink_core.control import ArmController
from twolink_core.parameter_file import NODE_SECTIONS
from twolink_ros import qos
from twolink_ros.messages import parse_joint_state
from twolink_ros.node_support import CountingNode
from twolink_ros.node_support import StampedInput
from twolink_ros.node_support import run_node
from twolink_ros.node_support import Throttled
from twolink_ros.parameters import ConfigParameters


class ControllerNode(CountingNode):
    """Thin ROS wrapper around :class:`twolink_core.control.ArmController`."""

    def __init__(self) -> None:
        super().__init__(interfaces.CONTROLLER_NODE)
        self._params = ConfigParameters(self, NODE_SECTIONS[interfaces.CONTROLLER_NODE],
                                        on_change=self._on_params,
                                        read_only=('robot', 'timing'),
                                        node_kind=interfaces.CONTROLLER_NODE)
        cfg = self._params.configs
        self.timing = cfg['timing']
        self.controller = ArmController(cfg['controller'], cfg['robot'],
                                        self.timing.control_period_s)
        self._warn = Throttled(self)
        self._pwm_pubs = [self.create_counted_publisher(Float64, t, qos.LOOP)
                          for t in interfaces.PWM]
        self._terms_pub = self.create_counted_publisher(
            Float64MultiArray, interfaces.CONTROLLER_TERMS, qos.LOOP)
        self.create_subscription(JointState, interfaces.ENCODER_STATES, self._on_encoder,
                                 qos.LOOP)
        self.create_subscription(JointState, interfaces.REFERENCE, self._on_reference,
                                 qos.LOOP)
        self._refs: deque = deque(maxlen=4 * self.timing.control_divisor
                                  // self.timing.trajectory_divisor + 8)
        self._pending = None            # (stamp, q, qd, since)
        self._fresh = True              # the next sample is the first from a clean state
        self._encoder = StampedInput(self, interfaces.ENCODER_STATES, self._warn,
                                     self.timing.plant_period_ns)
        self._reference = StampedInput(self, interfaces.REFERENCE, self._warn,
                                       self.timing.plant_period_ns
                                       * self.timing.trajectory_divisor)
        self._pwm_msg = Float64()
        self._terms_msg = Float64MultiArray()
        names = interfaces.CONTROLLER_TERM_NAMES
        self._terms_msg.layout.dim = [
            MultiArrayDimension(label='term:' + ','.join(names), size=len(names),
                                stride=2 * len(names)),
            MultiArrayDimension(label='joint:' + ','.join(interfaces.JOINT_NAMES), size=2,
                                stride=2)]
        self.create_timer(0.01, self._check_reference_timeout,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(f'controller mode {cfg["controller"].mode}, '
                               f'{self.timing.control_rate_hz:g} Hz')


    def _on_params(self, configs) -> None:
        self.controller.set_config(configs['controller'])

    def _on_reference(self, msg: JointState) -> None:
        got = self._reference.accept(lambda: parse_joint_state(msg, optional=('effort',)))
        if got is None:
            return
        verdict, stamp, v = got
        if verdict == 'restart':
            self._refs.clear()                         # time went back: plant restarted
        self._refs.append((stamp, v['position'], v['velocity'], v['effort'] or (0.0, 0.0)))
        if self._pending is not None and stamp >= self._required(self._pending[0]):
            stamp_p, q, qd, _ = self._pending
            self._pending = None
            self._compute(stamp_p, q, qd)

    def _required(self, stamp: int) -> int:
        """Stamp of the trajectory step whose reference the control step at ``stamp`` uses."""
        step = stamp // self.timing.plant_period_ns
        div = self.timing.trajectory_divisor
        return (step // div) * div * self.timing.plant_period_ns

    def _on_encoder(self, msg: JointState) -> None:
        got = self._encoder.accept(lambda: parse_joint_state(msg))
        if got is None:
            return
        verdict, stamp, v = got
        if verdict == 'restart':
            self._warn.warn('jump', 'encoder time went back: plant restarted, resetting')
            self.controller.reset()
            self._fresh = True
            self._pending = None
            # references of the old timeline (later than this stamp) no longer apply
            kept = [r for r in self._refs if r[0] <= stamp]
            self._refs.clear()
            self._refs.extend(kept)
        if not self.timing.is_control_step(stamp // self.timing.plant_period_ns):
            return
        if self._refs and self._refs[-1][0] >= self._required(stamp):
            self._compute(stamp, v['position'], v['velocity'])
        else:
            self._pending = (stamp, v['position'], v['velocity'], time.monotonic())

    def _check_reference_timeout(self) -> None:
        if self._pending is None:
            return
        stamp, q, qd, since = self._pending
        if time.monotonic() - since > self.timing.lockstep_timeout_s:
            self._pending = None
            if not self._refs:
                self._warn.warn('noref', f'no {interfaces.REFERENCE} yet: holding')
                return
            self._warn.warn('lateref', f'{interfaces.REFERENCE} late: using the last one')
            self._compute(stamp, q, qd, use_latest=True)

    def _compute(self, stamp: int, q, qd, use_latest: bool = False) -> None:
        ref = self._refs[-1]
        if not use_latest:
            for candidate in reversed(self._refs):
                if candidate[0] <= stamp:
                    ref = candidate
                    break
        out = self.controller.update(ref[1], ref[2], ref[3], q, qd)
        if self._fresh:
            self._fresh = False
            terms = ', '.join(f'{name}={getattr(out, name)!r}' for name in (
                'error', 'p', 'i', 'd', 'friction', 'feedforward', 'voltage'))
            self.get_logger().info(f'first control sample from a clean state at {stamp} ns '
                                   f'(integral from 0, derivative on the measured '
                                   f'velocity): {terms}')
        for j in (0, 1):
            self._pwm_msg.data = out.pwm[j]
            self._pwm_pubs[j].publish(self._pwm_msg)
        terms = []
        for name in interfaces.CONTROLLER_TERM_NAMES:
            pair = out.voltage if name == 'voltage' else getattr(out, name)
            terms.extend(pair)
        self._terms_msg.data = terms
        self._terms_pub.publish(self._terms_msg)


def main(args=None) -> int:
    return run_node(ControllerNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
