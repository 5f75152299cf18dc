"""Trajectory generator: step / set point, sinusoid, and the paper's Fig. 6-8 moves.

Inputs that replace the reference from their start (what was in force goes on until
then, as joint_trajectory_controller replaces a trajectory): ``joint_trajectory``
(trajectory_msgs/JointTrajectory), ``tip_target`` (geometry_msgs/PointStamped) and
``tip_path`` (nav_msgs/Path), tip points in the URDF's ``base_link`` reached along straight
lines through the inverse kinematics (:mod:`twolink_core.control.tip_path`).

Follows the simulated time of its own graph's plant: the stamps of ``joint_states``
(relative, so in the graph's namespace; ``/clock`` is absolute, and a second graph in
another namespace of the same domain publishes on it too); at every trajectory step publishes
``reference`` (sensor_msgs/JointState stamped with that time: desired position [rad],
velocity [rad/s], and acceleration [rad/s^2] in ``effort``). ``trajectory.*`` can be changed
while it runs. Parameters: ``robot.arm.*`` and ``timing.*`` (read-only), ``trajectory.*``.
"""
from __future__ import annotations

from dataclasses import dataclass

from geometry_msgs.msg import PointStamped
from nav_msgs.msg import Path
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from twolink_core import interfaces
from twolink_core.control.point_trajectory import PointTrajectory
from twolink_core.control.point_trajectory import validate
from twolink_core.control.tip_path import TipLimits
from twolink_core.control.tip_path import TipPath
from twolink_core.control.tip_path import TipWaypoint
from twolink_core.control.tip_path import validate_point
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


@dataclass(frozen=True)
class TipInput:
    """One tip point as a message gave it, with the fields a refusal names: ``frame_field``
    (its frame), ``point_field`` (its coordinates) and ``name`` (the waypoint in the
    planner's messages); ``time_s`` the graph time it is reached at (None: timed by
    the speed)."""

    frame_id: str
    x: float
    y: float
    z: float
    time_s: float | None
    frame_field: str
    point_field: str
    name: str

class TrajectoryNode(CountingNode):
    """Thin ROS wrapper around :class:`twolink_core.control.trajectory.Trajectory`."""

    def __init__(self) -> None:
        super().__init__(interfaces.TRAJECTORY_NODE)
        self._params = ConfigParameters(self, NODE_SECTIONS[interfaces.TRAJECTORY_NODE],
                                        on_change=self._on_params,
                                        read_only=('robot', 'timing'),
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
        #: the inputs that replace the parameters' reference, by start time (each one
        #: holds from its start until the next one's)
        self._overrides: list[PointTrajectory | TipPath] = []
        self._clock_ns = 0
        self._published_ns = -1             # the newest reference stamp sent (lead > 0)
        self.create_subscription(JointTrajectory, interfaces.JOINT_TRAJECTORY,
                                 self._on_joint_trajectory, qos.LOOP)
        self.create_subscription(PointStamped, interfaces.TIP_TARGET, self._on_tip_target,
                                 qos.LOOP)
        self.create_subscription(Path, interfaces.TIP_PATH, self._on_tip_path, qos.LOOP)
        self.get_logger().info(f'trajectory {cfg["trajectory"].kind}, '
                               f'{self.timing.trajectory_rate_hz:g} Hz')

    def _on_params(self, configs) -> None:
        self.trajectory = Trajectory(configs['trajectory'])
        self._overrides = []

    def _sample(self, t: float):
        for override in reversed(self._overrides):
            if t >= override.start_s:
                return override.sample(t)
        return self.trajectory.sample(t)

    def _replace_from(self, override) -> None:
        """Follow ``override`` from its start on, as joint_trajectory_controller replaces
        a trajectory: what was in force goes on until then, anything planned from that
        time on is dropped, and what can no longer be in force is forgotten."""
        kept = [o for o in self._overrides if o.start_s < override.start_s]
        now_s = self._clock_ns / NS_PER_S
        current = max((k for k, o in enumerate(kept) if o.start_s <= now_s), default=0)
        self._overrides = kept[current:] + [override]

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
        start_s = self._start_s(msg.header.stamp)
        trajectory = PointTrajectory(start_s, self._sample(start_s), points)
        self._replace_from(trajectory)
        self.get_logger().info(f'joint_trajectory: {len(points)} point(s), '
                               f'{trajectory.kind}, from {start_s:.3f} s to '
                               f'{trajectory.end_s:.3f} s')

    def _start_s(self, stamp) -> float:
        """When an input stamped ``stamp`` (graph time; 0: now) starts [s]: with a lead,
        the references up to the newest one sent stand, so after it."""
        stamp_ns = stamp.sec * NS_PER_S + stamp.nanosec
        now_ns = self._clock_ns if self._published_ns < 0 else max(
            self._clock_ns, self._published_ns + self._reference_period_ns)
        return (max(stamp_ns, now_ns) if stamp_ns else now_ns) / NS_PER_S

    def _on_tip_target(self, msg: PointStamped) -> None:
        """A tip target: a straight line from where the reference is, from the header
        stamp (graph time; 0: now)."""
        p = msg.point
        topic = interfaces.TIP_TARGET
        self._follow_tip(topic, msg.header.stamp, [TipInput(
            msg.header.frame_id, p.x, p.y, p.z, None, f'{topic}.header.frame_id',
            f'{topic}.point', topic)])

    def _on_tip_path(self, msg: Path) -> None:
        """Tip waypoints: each pose's stamp the graph time it is reached at, or all 0
        (timed by trajectory.tip_speed_m_s); a pose without a frame takes the path's."""
        topic = interfaces.TIP_PATH
        stamps = [pose.header.stamp.sec * NS_PER_S + pose.header.stamp.nanosec
                  for pose in msg.poses]
        timed = any(stamps)
        if timed and not all(stamps):
            self._warn.reject(topic, InputError(
                f'{topic}.poses: some poses have a stamp (the time they are reached at) '
                'and others not (give one on every pose or on none)'))
            return
        points = []
        for k, (pose, stamp) in enumerate(zip(msg.poses, stamps)):
            p = pose.pose.position
            frame_field = (f'{topic}.poses[{k}].header.frame_id' if pose.header.frame_id
                           else f'{topic}.header.frame_id')
            points.append(TipInput(pose.header.frame_id or msg.header.frame_id,
                                   p.x, p.y, p.z, stamp / NS_PER_S if timed else None,
                                   frame_field, f'{topic}.poses[{k}].pose.position',
                                   f'{topic}.poses[{k}]'))
        self._follow_tip(topic, msg.header.stamp, points)

    def _follow_tip(self, topic: str, stamp, points: list[TipInput]) -> None:
        """Plan the tip path (:class:`twolink_core.control.tip_path.TipPath`) and follow it;
        refused (the reason logged, throttled): the reference goes on as it was."""
        cfg = self._params.configs['trajectory']
        arm = self._params.configs['robot.arm']
        try:
            for point in points:
                validate_point(point.frame_id, point.x, point.y, point.z,
                               point.frame_field, point.point_field)
            start_s = self._start_s(stamp)
            path = TipPath(start_s, self._sample(start_s),
                           [TipWaypoint(point.x, point.y, point.time_s, name=point.name)
                            for point in points],
                           arm.link1_length_m, arm.link2_length_m, cfg.tip_elbow,
                           TipLimits(cfg.tip_speed_m_s, cfg.tip_singular_margin,
                                     cfg.position_limit_rad, cfg.velocity_limit_rad_s),
                           field=topic)
        except InputError as err:
            self._warn.reject(topic, err)
            return
        self._replace_from(path)
        x, y = path.tip_at(path.end_s)
        self.get_logger().info(f'{topic}: {len(points)} point(s), elbow {path.elbow}, to '
                               f'({x:.4f}, {y:.4f}) m, from {start_s:.3f} s to '
                               f'{path.end_s:.3f} s')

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
