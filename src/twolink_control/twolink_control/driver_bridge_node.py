"""Encoder/PWM driver bridge: the hardware-interface side (the only node a real arm changes).

Subscribes ``joint_states`` (the plant's truth) and ``joint{1,2}/pwm`` (std_msgs/Float64,
counts); publishes ``encoder/joint_states`` (6533-count quantised angle, windowed velocity)
and ``joint{1,2}/voltage`` (L298N output: duty clamped to [-255, 255], integer, of 12 V).

lockstep: after forwarding the encoder sample of a control step it waits for one PWM
command per joint and answers each with exactly one voltage, so the plant can count them.
realtime: every PWM command is converted and forwarded at once, and only the newest plant
sample and command are read (samples a stall left behind are skipped; the encoder's velocity then
spans the real interval).
Watchdog (wall clock): no command within ``timing.command_timeout_s`` (realtime) or, after
a control step's encoder sample, within ``timing.lockstep_timeout_s`` (lockstep) -> 0 V and
a warning; while tripped, lockstep steps are answered with 0 V until commands return,
at most one a plant period of wall time (:class:`twolink_core.timing.pacing.TrippedPace`: the
simulation runs on in real time, not as fast as the CPU allows).
The watchdog is :class:`twolink_core.timing.pacing.CommandWatchdog`.
``driver.backend: serial`` replaces the plant by the device on ``driver.port``
(:mod:`twolink_control.serial_backend`; realtime only): the device's watchdog and e-stop
act there, and this node publishes what it measures.
Parameters: ``robot.driver.*``, ``robot.encoder.*``, ``timing.*``, ``driver.*``
(read-only).
"""
from __future__ import annotations

import time

from rclpy.clock import Clock
from rclpy.clock import ClockType
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from twolink_control.serial_backend import SerialBackend
from twolink_core import interfaces
from twolink_core.errors import ParameterError
from twolink_core.graph.health import ERROR
from twolink_core.graph.health import OK
from twolink_core.model.encoder import Encoder
from twolink_core.model.motor import pwm_to_voltage
from twolink_core.parameter_file import NODE_SECTIONS
from twolink_core.timing.loopstats import SampleAnswers
from twolink_core.timing.pacing import CommandWatchdog
from twolink_core.timing.pacing import TrippedPace
from twolink_core.wire.cdr import encode_float64
from twolink_ros import qos
from twolink_ros.messages import MessageError
from twolink_ros.messages import joint_state_bytes
from twolink_ros.messages import parse_float64
from twolink_ros.messages import parse_joint_state
from twolink_ros.node_support import CountingNode
from twolink_ros.node_support import NodeDiagnostics
from twolink_ros.node_support import StampedInput
from twolink_ros.node_support import Throttled
from twolink_ros.parameters import ConfigParameters
from twolink_ros.process import raise_process_priority
from twolink_ros.process import run_node


class DriverBridgeNode(CountingNode):
    """Encoder model and PWM-to-voltage driver around the core's Encoder and motor."""

    def __init__(self) -> None:
        super().__init__(interfaces.BRIDGE_NODE)
        self._params = ConfigParameters(self, NODE_SECTIONS[interfaces.BRIDGE_NODE],
                                        read_only=('robot', 'timing', 'driver'),
                                        node_kind=interfaces.BRIDGE_NODE)
        cfg = self._params.configs
        self.timing = cfg['timing']
        self.driver = cfg['robot.driver']
        self.encoder = Encoder(cfg['robot.encoder'], self.timing.plant_period_s)
        self._pwm_limit = self.driver.pwm_max_counts * (1.0 + 1e-9)
        self._lockstep = self.timing.mode == 'lockstep'
        self._warn = Throttled(self)
        self._diagnostics = NodeDiagnostics(self, self._warn, self._status,
                                            self._published)
        self._enc_pub = self.create_counted_publisher(JointState, interfaces.ENCODER_STATES,
                                                      qos.LOOP)
        self._volt_pubs = [self.create_counted_publisher(Float64, t, qos.LOOP)
                           for t in interfaces.VOLTAGE]
        for j, topic in enumerate(interfaces.PWM):
            self.create_subscription(Float64, topic, lambda m, j=j: self._on_pwm(j, m),
                                     qos.loop_input(self.timing.mode), raw=True)
        self._answers = SampleAnswers()     # realtime: encoder sample -> command latency
        if self.timing.mode == 'realtime':        # the control path, just below the plant
            raise_process_priority(self, self.timing.realtime_priority - 10)
        self._serial: SerialBackend | None = None
        if cfg['driver'].backend == 'serial':
            if self._lockstep:
                raise ParameterError('driver.backend', 'serial',
                                     'needs timing.mode realtime (a device has its own clock)')
            self._serial = SerialBackend(self, cfg['driver'], self.encoder, self.driver,
                                         self.timing, self._enc_pub, self._publish_voltage,
                                         self._answers, self._diagnostics, self._warn)
            return
        # realtime: only the newest plant sample matters (as for the controller): a
        # backlog after a stall is skipped, not replayed, so the watchdog's timer, queued
        # behind it on the executor, is not held back by it either
        self.create_subscription(JointState, interfaces.JOINT_STATES, self._on_state,
                                 qos.loop_input(self.timing.mode), raw=True)
        self._states = StampedInput(self, interfaces.JOINT_STATES, self._warn,
                                    self.timing.plant_period_ns,
                                    max_gap_steps=self.timing.max_gap_steps(
                                        self.timing.plant_period_ns))
        self._watchdog = CommandWatchdog(self._lockstep, self.timing.lockstep_timeout_s
                                         if self._lockstep else self.timing.command_timeout_s)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(0.005, self._check_watchdog, clock=steady)
        # lockstep, tripped: 0 V answers paced at the plant period of wall time
        self._pace = TrippedPace(self.timing.plant_period_s)
        self._pace_timer = self.create_timer(self.timing.plant_period_s, self._answer_owed,
                                             clock=steady)
        self._pace_timer.cancel()


    def _publish_voltage(self, joint: int, volts: float) -> None:
        self._volt_pubs[joint].publish(encode_float64(volts))

    def _on_state(self, msg: bytes) -> None:
        got = self._states.accept(lambda: parse_joint_state(msg, need=('position',)))
        if got is None:
            return                                    # rejected, or a step seen already
        verdict, stamp, values = got
        if verdict == 'restart':
            # a new lockstep timeline (t = 0) starts the watchdog afresh too: a trip left
            # from the old run would answer its first steps; realtime, and a resync after
            # a gap, keep it (a reset would disarm it with the controller perhaps gone)
            fresh = self._lockstep and stamp == 0
            self._warn.warn('jump', f'{interfaces.JOINT_STATES} time went back to '
                            f'{stamp / 1e9:g} s: plant restarted, resetting the encoder'
                            + (' and the watchdog' if fresh else ''))
            self.encoder.reset()
            if fresh:
                self._watchdog.reset()
                self._pace.clear()
        q, qd = self.encoder.measure(*values['position'],
                                     step=stamp // self.timing.plant_period_ns)
        self._enc_pub.publish(joint_state_bytes(stamp, q, qd))
        control_step = self.timing.is_control_step(stamp // self.timing.plant_period_ns)
        if control_step and not self._lockstep:
            self._answers.sample_sent(time.monotonic())
        if self._lockstep and control_step:
            now = time.monotonic()
            for j in self._pace.request(self._watchdog.control_step(now), now):
                self._publish_voltage(j, 0.0)           # answered by us while tripped
            if self._pace.owed:
                self._pace_timer.reset()

    def _answer_owed(self) -> None:
        for j in self._pace.due(time.monotonic()):
            self._publish_voltage(j, 0.0)
        if not self._pace.owed:
            self._pace_timer.cancel()

    def _on_pwm(self, joint: int, msg: bytes) -> None:
        try:
            pwm = parse_float64(msg, f'{interfaces.PWM[joint]}.data', self._pwm_limit)
        except MessageError as err:
            self._warn.reject(interfaces.PWM[joint], err)
            return
        if self._serial is not None:
            self._serial.command(joint, pwm)
            return
        now = time.monotonic()
        if not self._lockstep:
            self._answers.command(joint, now)
        verdict = self._watchdog.command(joint, now)
        if verdict == 'first':
            self.get_logger().info(f'{interfaces.PWM[joint]}: first command: the loop is '
                                   'closed through the bridge')
        elif verdict == 'resumed':
            self.get_logger().info(f'{interfaces.PWM[joint]}: commands resumed')
            self._warn.rearm(f'watchdog{joint}')     # the next trip is a new one: log it
            if self._lockstep and not self._pace.take(joint):
                return              # that step was already answered with 0 V
        elif verdict == 'unsolicited':
            self._warn.warn(f'unsolicited{joint}', f'{interfaces.PWM[joint]}: command '
                            'outside a control step ignored (lockstep)')
            return
        self._publish_voltage(joint, pwm_to_voltage(pwm, self.driver))

    def _check_watchdog(self) -> None:
        for j in self._watchdog.check(time.monotonic()):
            self._publish_voltage(j, 0.0)
            self._warn.warn(f'watchdog{j}', f'watchdog: no command on {interfaces.PWM[j]} '
                            f'for {self._watchdog.timeout_s:g} s, output 0 V', level=ERROR)

    def _status(self) -> tuple[int, str, dict]:
        """``/diagnostics`` output task: the watchdog (ERROR while it holds a joint at
        0 V) or, against a device, the serial backend's own status."""
        if self._serial is not None:
            return OK, 'serial device (see the device task)', {}
        tripped = [interfaces.PWM[j] for j, t in enumerate(self._watchdog.tripped) if t]
        values = {f'watchdog {interfaces.PWM[j]}': 'tripped: 0 V' if t else 'ok'
                  for j, t in enumerate(self._watchdog.tripped)}
        if tripped:
            return ERROR, 'watchdog: 0 V on ' + ', '.join(tripped), values
        return OK, 'commands flowing', values

    def destroy_node(self) -> None:
        if self._serial is not None:
            self._serial.close()
        if not self._lockstep and self._answers.stats.count:
            st = self._answers.stats.summary()
            self.get_logger().info(
                f'realtime stats: samples={st["count"] + st["unanswered"]} '
                f'unanswered={st["unanswered"]} latency_p50_ms={st["p50_ms"]:.3f} '
                f'latency_p99_ms={st["p99_ms"]:.3f} latency_max_ms={st["max_ms"]:.3f}')
        super().destroy_node()


def main(args=None) -> int:
    return run_node(DriverBridgeNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
