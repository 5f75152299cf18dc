"""Trajectory generator: step / set point, sinusoid, and the paper's Fig. 6-8 moves.

Subscribes ``/clock`` (the plant's simulated time); at every trajectory step publishes
``reference`` (sensor_msgs/JointState stamped with that time: desired position [rad],
velocity [rad/s], and acceleration [rad/s^2] in ``effort``). ``trajectory.*`` can be changed
while it runs. Parameters: ``timing.*`` (read-only), ``trajectory.*``.
"""
from __future__ import annotations

from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState

from twolink_core import interfaces
from twolink_core.parameter_file import NODE_SECTIONS
from twolink_core.timing import NS_PER_S
from twolink_core.trajectory import Trajectory
from twolink_ros import qos
from twolink_ros.messages import joint_state_bytes
from twolink_ros.messages import parse_clock
from twolink_ros.node_support import CountingNode
from twolink_ros.node_support import StampedInput
from twolink_ros.node_support import Throttled
from twolink_ros.node_support import run_node
from twolink_ros.parameters import ConfigParameters


class TrajectoryNode(CountingNode):
    """Thin ROS wrapper around :class:`twolink_core.trajectory.Trajectory`."""

    def __init__(self) -> None:
        super().__init__(interfaces.TRAJECTORY_NODE)
        self._params = ConfigParameters(self, NODE_SECTIONS[interfaces.TRAJECTORY_NODE],
                                        on_change=self._on_params, read_only=('timing',),
                                        node_kind=interfaces.TRAJECTORY_NODE)
        cfg = self._params.configs
        self.timing = cfg['timing']
        self.trajectory = Trajectory(cfg['trajectory'])
        self._pub = self.create_counted_publisher(JointState, interfaces.REFERENCE, qos.LOOP)
        self.create_subscription(ClockMsg, interfaces.CLOCK, self._on_clock, qos.CLOCK,
                                 raw=True)
        self._warn = Throttled(self)
        self._clock_input = StampedInput(self, interfaces.CLOCK, self._warn,
                                         self.timing.plant_period_ns, field='clock',
                                         max_gap_steps=self.timing.max_gap_steps(
                                             self.timing.plant_period_ns))
        self.get_logger().info(f'trajectory {cfg["trajectory"].kind}, '
                               f'{self.timing.trajectory_rate_hz:g} Hz')


    def _on_params(self, configs) -> None:
        self.trajectory = Trajectory(configs['trajectory'])

    def _on_clock(self, msg: bytes) -> None:
        got = self._clock_input.accept(lambda: (parse_clock(msg), None))
        if got is None or not self.timing.is_trajectory_step(
                got[1] // self.timing.plant_period_ns):
            return
        stamp = got[1]
        s = self.trajectory.sample(stamp / NS_PER_S)
        self._pub.publish(joint_state_bytes(stamp, s.position, s.velocity, s.acceleration))


def main(args=None) -> int:
    return run_node(TrajectoryNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
