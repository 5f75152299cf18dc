"""Tip targets (geometry_msgs/PointStamped on tip_target) and tip paths (nav_msgs/Path on
tip_path) through the graph: the trajectory generator plans a straight line of the tip
through the inverse kinematics, the arm follows it; what cannot be done is refused with
the reason and the reference goes on as it was."""
from geometry_msgs.msg import PointStamped
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path
import numpy as np
import pytest
from sensor_msgs.msg import JointState

from graph_helpers import figure
from graph_helpers import joint_state_arrays
from graph_helpers import wait_for_log
from twolink_core import interfaces
from twolink_core.control.tip_path import TipLimits
from twolink_core.control.tip_path import TipPath
from twolink_core.control.tip_path import TipWaypoint
from twolink_core.control.trajectory import Trajectory
from twolink_core.control.trajectory import TrajectoryConfig
from twolink_core.model import kinematics
from twolink_core.model.params import ArmParams

pytestmark = pytest.mark.ros
ARM = ArmParams()
L1, L2 = ARM.link1_length_m, ARM.link2_length_m
CFG = TrajectoryConfig()
LIMITS = TipLimits(CFG.tip_speed_m_s, CFG.tip_singular_margin, CFG.position_limit_rad,
                   CFG.velocity_limit_rad_s)
START_S = 1.5                     # after the default step has settled (1.2 s)
TARGET = (0.30, 0.10)


def stamp_of(header, t):
    header.stamp.sec, header.stamp.nanosec = int(t), int(round((t % 1.0) * 1e9))


def point(x, y, z=0.0, frame='base_link', start_s=START_S):
    msg = PointStamped()
    msg.header.frame_id = frame
    stamp_of(msg.header, start_s)
    msg.point.x, msg.point.y, msg.point.z = x, y, z
    return msg


def path_message(points, start_s=START_S):
    msg = Path()
    msg.header.frame_id = 'base_link'
    stamp_of(msg.header, start_s)
    for x, y, t in points:
        pose = PoseStamped()
        if t is not None:
            stamp_of(pose.header, t)
        pose.pose.position.x, pose.pose.position.y = x, y
        msg.poses.append(pose)
    return msg


def tips(positions):
    x, y = kinematics.forward(positions[:, 0], positions[:, 1], L1, L2)
    return np.column_stack([x, y])


def check_reference(refs, plans, default):
    """Every reference the generator sent equals the plan in force at its time (each plan
    from its start; the default step before the first), to 1e-12."""
    stamps, ref_pos, ref_vel = refs
    for stamp, pos, vel in zip(stamps, ref_pos, ref_vel):
        t = stamp / 1e9
        plan = next((p for p in reversed(plans) if t >= p.start_s), default)
        want = plan.sample(t)
        assert tuple(pos) == pytest.approx(want.position, abs=1e-12), t
        assert tuple(vel) == pytest.approx(want.velocity, abs=1e-12), t


def standing_error_mm(tip, stamps, from_s, until_s, target):
    """The tip's largest distance from ``target`` between ``from_s`` and ``until_s`` [mm]
    (standing, the integral and friction keep it moving by a count or two)."""
    window = (stamps >= from_s * 1e9) & (stamps <= until_s * 1e9)
    return 1000.0 * float(np.hypot(*(tip[window] - np.array(target)).T).max())


@pytest.mark.timeout(120)
def test_a_tip_target_then_a_timed_path_are_followed_and_bad_ones_refused(make_session):
    """One lockstep run: four bad targets and a bad path refused; a target from the set
    point at 1.5 s, then, stamped to start after it, a path of two timed points. The
    default controller: on the way the tip lags the line's timing (behind it) and leaves
    it by a few millimetres, most where the quintic is slow and friction sticks (measured
    5.1 mm off, 7.8 mm behind at 0.1 m/s; controller.mode pid_friction_feedforward: 6.1
    and 10.7 mm); standing, the integral and static friction keep it hunting by a few
    encoder counts (measured: 0.84 mm from the target, 1.44 mm from the path's end)."""
    default = Trajectory(CFG)
    target = TipPath(START_S, default.sample(START_S), [TipWaypoint(*TARGET)], L1, L2,
                     'keep', LIMITS, field=interfaces.TIP_TARGET)
    path_start_s = 6.5                   # the target reached (4.68 s), then standing
    assert path_start_s > target.end_s + 1.0
    waypoints = [(0.30, 0.16, path_start_s + 1.5), (0.22, 0.22, path_start_s + 3.0)]
    path = TipPath(path_start_s, target.sample(path_start_s),
                   [TipWaypoint(*w) for w in waypoints], L1, L2, 'keep', LIMITS)
    end_s = path.end_s + 3.0
    session = make_session()
    refs = session.record(interfaces.REFERENCE, JointState)
    states = session.record(interfaces.JOINT_STATES, JointState)
    pubs = {interfaces.TIP_TARGET: session.publisher(interfaces.TIP_TARGET, PointStamped),
            interfaces.TIP_PATH: session.publisher(interfaces.TIP_PATH, Path)}
    session.start(start_simulation=False)
    session.spin_until(lambda: all(p.get_subscription_count() >= 1 for p in pubs.values()),
                       30, 'the generator')
    logs = lambda: ''.join(open(p.log_path).read() for p in session.graph.nodes)  # noqa: E731
    for msg in (point(*TARGET, frame='world'), point(*TARGET, z=0.05), point(0.6, 0.0),
                point(0.4899, 0.0), point(*TARGET)):
        pubs[interfaces.TIP_TARGET].publish(msg)
    # the target planned before the path arrives (two topics keep no order between them),
    # and both before the plant's first step, however fast lockstep runs
    wait_for_log(session, logs, 'tip_target: 1 point(s)')
    pubs[interfaces.TIP_PATH].publish(path_message([(0.30, 0.16, 1.0), (0.22, 0.22, None)]))
    pubs[interfaces.TIP_PATH].publish(path_message(waypoints, start_s=path_start_s))
    wait_for_log(session, logs, 'tip_path: 2 point(s)')
    session.start_simulation()
    session.run_until_sim_time(end_s, timeout_s=120)
    session.settle_last_step()
    session.close()
    refs = joint_state_arrays(refs.messages)
    check_reference(refs, [target, path], default)
    ref_stamps, ref_pos, _ = refs
    for x, y, t in waypoints:                        # each point at its time, exactly
        k = int(np.flatnonzero(ref_stamps == round(t * 1e9))[0])
        assert tips(ref_pos[k:k + 1])[0] == pytest.approx((x, y), abs=1e-12)
    # followed: where the tip stands, and how far off the line it went on the way
    stamps, pos, _ = joint_state_arrays(states.messages)
    tip = tips(pos)
    moving = (stamps >= START_S * 1e9) & (stamps <= target.end_s * 1e9)
    a = np.array(target.tip_at(START_S))
    d = np.array(TARGET) - a
    rel = tip[moving] - a
    off_line = np.abs(d[0] * rel[:, 1] - d[1] * rel[:, 0]) / np.hypot(*d)
    behind = [1000.0 * float(np.hypot(*(tip[k] - np.array(target.tip_at(stamps[k] / 1e9)))))
              for k in np.flatnonzero(moving)]
    at_target = standing_error_mm(tip, stamps, target.end_s + 0.5, path_start_s, TARGET)
    at_end = standing_error_mm(tip, stamps, path.end_s + 0.5, end_s, waypoints[-1][:2])
    figure('tip_target_error_standing_mm', round(at_target, 3))
    figure('tip_target_off_line_max_mm', round(1000.0 * float(off_line.max()), 3))
    figure('tip_target_behind_the_path_max_mm', round(max(behind), 3))
    figure('tip_path_error_standing_mm', round(at_end, 3))
    assert at_target < 2.0 and at_end < 2.0, (at_target, at_end)
    assert 1000.0 * off_line.max() < 8.0, off_line.max()
    log = logs()
    for needle in ("tip_target.header.frame_id: 'world'", 'tip_target.point.z: 0.05 m',
                   'too far', 'where the arm is straight', 'some poses have a stamp'):
        assert needle in log, needle
    assert 'tip_target: 1 point(s), elbow down, to (0.3000, 0.1000) m' in log
