"""trajectory_msgs/JointTrajectory on joint_trajectory: the trajectory generator follows it
(interpolated like joint_trajectory_controller), the arm follows, the bag records it; bad
trajectories are refused with the reason and change nothing."""
import math

from builtin_interfaces.msg import Duration
import numpy as np
import pytest
from rclpy.duration import Duration as WaitDuration
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory
from trajectory_msgs.msg import JointTrajectoryPoint

from graph_helpers import joint_state_arrays
from twolink_core import interfaces
from twolink_core.control.point_trajectory import PointTrajectory
from twolink_core.control.point_trajectory import validate
from twolink_core.control.trajectory import Trajectory
from twolink_core.control.trajectory import TrajectoryConfig

pytestmark = pytest.mark.ros
START_S = 0.5
POINTS = [(0.5, (-1.3, 0.4), (0.2, 0.0)), (1.5, (-0.9, 0.8), (0.0, 0.1)),
          (2.5, (-1.1, 0.5), (0.0, 0.0))]


def message(names=interfaces.JOINT_NAMES, points=POINTS, start_s=START_S):
    msg = JointTrajectory()
    msg.header.stamp.sec = int(start_s)
    msg.header.stamp.nanosec = int(round((start_s % 1.0) * 1e9))
    msg.joint_names = list(names)
    for t, q, v in points:
        p = JointTrajectoryPoint(positions=list(q), velocities=list(v))
        p.time_from_start = Duration(sec=int(t), nanosec=int(round((t % 1.0) * 1e9)))
        msg.points.append(p)
    return msg


@pytest.mark.timeout(120)
def test_a_sent_trajectory_is_followed_recorded_and_bad_ones_refused(make_session, tmp_path):
    session = make_session(record_to=str(tmp_path / 'bag'))
    refs = session.record(interfaces.REFERENCE, JointState)
    states = session.record(interfaces.JOINT_STATES, JointState)
    pub = session.publisher(interfaces.JOINT_TRAJECTORY, JointTrajectory)
    session.start(start_simulation=False)
    session.spin_until(lambda: pub.get_subscription_count() >= 2, 30, 'subscribers')
    bad = [message(names=('joint1', 'elbow')),
           message(points=[POINTS[1], POINTS[0]]),
           message(points=[(1.0, (math.nan, 0.0), (0.0, 0.0))]),
           message(points=[(1.0, (9.0, 0.0), (0.0, 0.0))])]
    for msg in bad:
        pub.publish(msg)
    pub.publish(message())
    # acknowledged by the generator (and the recorder) before the plant's first /clock,
    # so the generator has it before its first step, however fast lockstep runs
    assert pub.wait_for_all_acked(WaitDuration(seconds=30)), 'joint_trajectory not acknowledged'
    session.start_simulation()
    session.run_until_sim_time(4.0, timeout_s=120)
    session.settle_last_step()
    session.close()
    stamps, ref_pos, ref_vel = joint_state_arrays(refs.messages)
    # the reference: the default step until START_S, then the points, offline, exactly
    default = Trajectory(TrajectoryConfig())
    points = validate(interfaces.JOINT_NAMES, [
        {'time_s': t, 'positions': q, 'velocities': v} for t, q, v in POINTS],
        interfaces.JOINT_NAMES, 2 * math.pi, 10.0)
    expected = PointTrajectory(START_S, default.sample(START_S), points)
    for stamp, pos, vel in zip(stamps, ref_pos, ref_vel):
        t = stamp / 1e9
        want = expected.sample(t) if t >= START_S else default.sample(t)
        assert tuple(pos) == pytest.approx(want.position, abs=1e-12), t
        assert tuple(vel) == pytest.approx(want.velocity, abs=1e-12), t
    # followed: at the end the arm holds the last point
    _, pos, _ = joint_state_arrays(states.messages[-200:])
    assert np.degrees(np.abs(pos[-1] - np.array(POINTS[-1][1]))).max() < 1.0
    log = ''.join(open(p.log_path).read() for p in session.graph.nodes)
    for needle in ('unknown joint', 'is not after the previous point', 'not finite',
                   'beyond the limit'):
        assert f'rejected {interfaces.JOINT_TRAJECTORY}' in log and needle in log, needle
    assert 'joint_trajectory: 3 point(s), cubic' in log
    from twolink_analysis.bagread import read_bag
    bag = read_bag(str(tmp_path / 'bag'))
    assert bag.counts.get('/twolink/joint_trajectory') == 5
