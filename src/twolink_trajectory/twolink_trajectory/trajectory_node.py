"""Trajectory generator: step / set point, sinusoid, and the paper's Fig. 6-8 moves.

Follows the simulated time of its own graph's plant: the stamps of ``joint_states``
(relative, so in the graph's namespace; ``/clock`` is absolute, and a second graph in
another namespace of the same domain publishes on it too); at every trajectory step publishes
``reference`` (sensor_msgs/JointState stamped with that time: desired position [rad],
velocity [rad/s], and acceleration [rad/s^2] in ``effort``). ``trajectory.*`` can be changed
while it runs. Parameters: ``timing.*`` (read-only), ``trajectory.*``.
"""
from __future__ import annotations

from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from twolink_core import interfaces
from twolink_core.control.point_trajectory import PointTrajectory
from twolink_core.control.point_trajectory import validate
from twolink_core.control.trajectory import Trajectory
from twolink_core.errors import InputError
from twolink_core.parameter_file import NODE_SECTIONS
from twolink_core.timing.rates import NS_PER_S
from twolink_ros import qos
from twolink_ros.messages import joint_state_bytes
from twolink_ros.messages import parse_joint_state
from twolink_ros.node_support import CountingNode
from twolink_ros.node_support import LiveFeed
from twolink_ros.node_support import NodeDiagnostics
from twolink_ros.node_support import StampedInput
from twolink_ros.node_support import Throttled
from twolink_ros.parameters import ConfigParameters
from twolink_ros.process import run_node


class TrajectoryNode(CountingNode):
    """Thin ROS wrapper around :class:`twolink_core.control.trajectory.Trajectory`."""

    def __init__(self) -> None:
        super().__init__(interfaces.TRAJECTORY_NODE)
        self._params = ConfigParameters(self, NODE_SECTIONS[interfaces.TRAJECTORY_NODE],
                                        on_change=self._on_params, read_only=('timing',),
                                        node_kind=interfaces.TRAJECTORY_NODE)
        cfg = self._params.configs
        self.timing = cfg['timing']
        self.trajectory = Trajectory(cfg['trajectory'])
        self._pub = self.create_counted_publisher(JointState, interfaces.REFERENCE, qos.LOOP)
        self._live = LiveFeed(self, self.timing, {interfaces.REFERENCE: JointState})
        # every step in lockstep (each trajectory step is published); realtime, the newest
        self.create_subscription(JointState, interfaces.JOINT_STATES, self._on_clock,
                                 qos.loop_input(self.timing.mode),
                                 raw=True)
        self._warn = Throttled(self)
        self._diagnostics = NodeDiagnostics(self, self._warn, None, self._published)
        self._clock_input = StampedInput(self, interfaces.JOINT_STATES, self._warn,
                                         self.timing.plant_period_ns,
                                         max_gap_steps=self.timing.max_gap_steps(
                                             self.timing.plant_period_ns))
        self._points: PointTrajectory | None = None
        self._clock_ns = 0
        self._published_ns = -1             # the newest reference stamp sent (lead > 0)
        self.create_subscription(JointTrajectory, interfaces.JOINT_TRAJECTORY,
                                 self._on_joint_trajectory, qos.LOOP)
        self.get_logger().info(f'trajectory {cfg["trajectory"].kind}, '
                               f'{self.timing.trajectory_rate_hz:g} Hz')

    def _on_params(self, configs) -> None:
        self.trajectory = Trajectory(configs['trajectory'])
        self._points = None

    def _sample(self, t: float):
        if self._points is not None and t >= self._points.start_s:
            return self._points.sample(t)
        return self.trajectory.sample(t)

    def _on_joint_trajectory(self, msg: JointTrajectory) -> None:
        """A joint_trajectory_controller-style trajectory: from its header stamp (graph
        time; 0: now), replacing what the reference was doing."""
        cfg = self._params.configs['trajectory']
        try:
            points = validate(msg.joint_names, [
                {'time_s': p.time_from_start.sec + p.time_from_start.nanosec * 1e-9,
                 'positions': p.positions, 'velocities': p.velocities,
                 'accelerations': p.accelerations} for p in msg.points],
                interfaces.JOINT_NAMES, cfg.position_limit_rad, cfg.velocity_limit_rad_s)
        except InputError as err:
            self._warn.reject(interfaces.JOINT_TRAJECTORY, err)
            return
        stamp_ns = msg.header.stamp.sec * NS_PER_S + msg.header.stamp.nanosec
        # with a lead, the references up to the newest one sent stand: start after it
        now_ns = self._clock_ns if self._published_ns < 0 else max(
            self._clock_ns, self._published_ns + self._reference_period_ns)
        start_ns = max(stamp_ns, now_ns) if stamp_ns else now_ns
        start_s = start_ns / NS_PER_S
        self._points = PointTrajectory(start_s, self._sample(start_s), points)
        self.get_logger().info(f'joint_trajectory: {len(points)} point(s), '
                               f'{self._points.kind}, from {start_s:.3f} s to '
                               f'{self._points.end_s:.3f} s')

    @property
    def _reference_period_ns(self) -> int:
        return self.timing.plant_period_ns * self.timing.trajectory_divisor

    def _publish(self, stamp: int) -> None:
        s = self._sample(stamp / NS_PER_S)
        data = joint_state_bytes(stamp, s.position, s.velocity, s.acceleration)
        self._pub.publish(data)
        self._live.offer(interfaces.REFERENCE, stamp, data)

    def _on_clock(self, msg: bytes) -> None:
        got = self._clock_input.accept(lambda: (parse_joint_state(msg, need=())[0], None))
        if got is None:
            return
        verdict, stamp = got[0], got[1]
        self._clock_ns = stamp
        lead_ns = int(round(self._params.configs['trajectory'].lead_s * NS_PER_S))
        if lead_ns <= 0:
            self._published_ns = -1
            if self.timing.is_trajectory_step(stamp // self.timing.plant_period_ns):
                self._publish(stamp)
            return
        # ahead by the lead: every reference step up to stamp + lead, each once; after a
        # restart or a stall that left them behind, from the current step on
        period = self._reference_period_ns
        first = self._published_ns + period
        if verdict == 'restart' or self._published_ns < 0 or first < stamp:
            first = -(-stamp // period) * period
        for ref_ns in range(first, stamp + lead_ns + 1, period):
            self._publish(ref_ns)
            self._published_ns = ref_ns


def main(args=None) -> int:
    return run_node(TrajectoryNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
