"""Tip targets through the inverse kinematics: straight lines of the tip, on one elbow
branch, within the joint limits; what cannot be done is refused with the reason."""
import math

import numpy as np
import pytest

from twolink_core.control.tip_path import QUINTIC_PEAK
from twolink_core.control.tip_path import TipLimits
from twolink_core.control.tip_path import TipPath
from twolink_core.control.tip_path import TipWaypoint
from twolink_core.control.tip_path import elbow_of
from twolink_core.control.tip_path import validate_point
from twolink_core.control.trajectory import ReferenceSample
from twolink_core.errors import InputError
from twolink_core.model import kinematics
from twolink_core.model.params import ArmParams

ARM = ArmParams()
L1, L2 = ARM.link1_length_m, ARM.link2_length_m
LIMITS = TipLimits(speed_m_s=0.1, singular_margin=0.05, position_limit_rad=2 * math.pi,
                   velocity_limit_rad_s=10.0)
#: 60 deg up from hanging on both joints (the set point): elbow 'down' (sin q2 > 0)
POSE = (math.radians(-30.0), math.radians(60.0))


def at_rest(q, t=1.0):
    return ReferenceSample(t, q, (0.0, 0.0), (0.0, 0.0))


def path(*points, start=POSE, elbow='keep', limits=LIMITS):
    return TipPath(1.0, at_rest(start), [TipWaypoint(*p) for p in points], L1, L2, elbow,
                   limits)


def tip(q):
    x, y = kinematics.forward(q[0], q[1], L1, L2)
    return float(x), float(y)


def test_joint_rates_are_the_derivatives_of_the_tip():
    rng = np.random.default_rng(3)
    for _ in range(50):
        q = rng.uniform(-3, 3, 2)
        if abs(math.sin(q[1])) < 0.2:
            continue
        qd, qdd = rng.uniform(-2, 2, 2), rng.uniform(-5, 5, 2)
        jac = kinematics.jacobian(*q, L1, L2)
        h = 1e-6
        jac_next = kinematics.jacobian(*(q + h * qd), L1, L2)
        pd = jac @ qd
        pdd = jac @ qdd + (jac_next - jac) / h @ qd
        got_qd, got_qdd = kinematics.joint_rates(*q, *pd, *pdd, L1, L2)
        assert got_qd == pytest.approx(qd, abs=1e-9)
        assert got_qdd == pytest.approx(qdd, abs=1e-4)


def test_the_tip_follows_the_straight_line_and_arrives_at_rest():
    start_tip = tip(POSE)
    target = (start_tip[0] - 0.12, start_tip[1] + 0.08)
    p = path(target)
    length = math.hypot(0.12, 0.08)
    assert p.end_s - p.start_s == pytest.approx(QUINTIC_PEAK * length / 0.1)
    ts = np.linspace(p.start_s, p.end_s, 400)
    speeds = []
    for t in ts:
        s = p.sample(t)
        x, y = tip(s.position)
        # on the line (the IK's round trip: 1e-12 m), and where the line's timing puts it
        assert (x, y) == pytest.approx(p.tip_at(t), abs=1e-12)
        cross = (x - start_tip[0]) * 0.08 + (y - start_tip[1]) * 0.12
        assert abs(cross) / length < 1e-12
        speeds.append(np.hypot(*(kinematics.jacobian(*s.position, L1, L2) @ s.velocity)))
        assert elbow_of(s.position[1]) == 'down'
    assert max(speeds) == pytest.approx(0.1, rel=1e-3)
    first, last = p.sample(p.start_s), p.sample(p.end_s + 1.0)
    assert first.position == pytest.approx(POSE, abs=1e-12)
    assert first.velocity == pytest.approx((0.0, 0.0), abs=1e-12)
    assert tip(last.position) == pytest.approx(target, abs=1e-12)
    assert last.velocity == (0.0, 0.0) and last.acceleration == (0.0, 0.0)


def test_velocities_and_accelerations_are_the_derivatives_of_the_angles():
    p = path((0.30, 0.10), (0.20, 0.25))
    ts = np.linspace(p.start_s, p.end_s, 4001)
    q = np.array([p.sample(t).position for t in ts])
    qd = np.array([p.sample(t).velocity for t in ts])
    qdd = np.array([p.sample(t).acceleration for t in ts])
    h = ts[1] - ts[0]
    assert np.allclose(np.gradient(q, h, axis=0)[2:-2], qd[2:-2], atol=2e-4)
    assert np.allclose(np.gradient(qd, h, axis=0)[2:-2], qdd[2:-2], atol=2e-2)
    assert np.max(np.abs(np.diff(q, axis=0))) < 0.01           # continuous, no 2 pi jump


def test_timed_waypoints_are_reached_at_their_times():
    p = path((0.30, 0.10, 3.0), (0.20, 0.25, 5.0))
    assert p.end_s == 5.0
    assert tip(p.sample(3.0).position) == pytest.approx((0.30, 0.10), abs=1e-12)
    assert p.sample(3.0).velocity == pytest.approx((0.0, 0.0), abs=1e-9)
    assert tip(p.sample(5.0).position) == pytest.approx((0.20, 0.25), abs=1e-12)


def test_a_joint_speed_limit_slows_an_untimed_segment_and_refuses_a_timed_one():
    slow = TipLimits(1.0, 0.05, 2 * math.pi, 1.0)
    p = path((0.30, 0.10), limits=slow)
    ts = np.linspace(p.start_s, p.end_s, 2001)
    peak = max(max(abs(v) for v in p.sample(t).velocity) for t in ts)
    assert 0.95 < peak <= 1.0
    with pytest.raises(InputError, match='beyond the limit 1 rad/s'):
        path((0.30, 0.10, 1.2), limits=slow)


def test_the_elbow_branch_is_kept_and_a_change_refused():
    up_pose = (math.radians(30.0), math.radians(-60.0))
    p = path((0.30, 0.10), start=up_pose)
    assert p.elbow == 'up' and p.sample(p.end_s).position[1] < 0.0
    assert path((0.30, 0.10), start=up_pose, elbow='up').elbow == 'up'
    with pytest.raises(InputError, match="elbow 'down' asked, the arm is elbow 'up'"):
        path((0.30, 0.10), start=up_pose, elbow='down')


@pytest.mark.parametrize('points,needle', [
    ([(0.6, 0.0)], 'too far'),
    ([(0.01, 0.0)], 'too near'),
    # through the straight arm: both ends reachable, the line grazes the outer circle
    ([(0.4899, 0.0)], 'straight'),
    # across the base: the line passes inside the inner circle
    ([(-0.2, 0.2), (0.2, -0.2)], 'nearer the base'),
    # near it: the arm folded back on itself
    ([(-0.2, 0.0547)], 'folded'),
    ([(0.30, 0.10, 0.5)], 'not after'),
])
def test_what_cannot_be_done_is_refused_naming_the_point(points, needle):
    with pytest.raises(InputError, match=needle) as err:
        path(*points)
    if len(points) > 1:
        assert 'tip_target.poses[' in str(err.value)


def test_points_off_the_plane_or_in_another_frame_are_refused():
    fields = ('tip_target.header.frame_id', 'tip_target.point')
    validate_point('', 0.3, 0.1, 0.0, *fields)
    validate_point('base_link', 0.3, 0.1, 1e-9, *fields)
    for frame, z, needle in (('world', 0.0, r'tip_target.header.frame_id: .world.'),
                             ('', 0.01, r'tip_target.point.z: 0.01 m: .* x-y plane'),
                             ('', math.nan, r'tip_target.point.z: not finite')):
        with pytest.raises(InputError, match=needle):
            validate_point(frame, 0.3, 0.1, z, *fields)


def test_q2_past_pi_stays_continuous():
    start = (POSE[0], POSE[1] + 2 * math.pi)              # the same pose, a turn on
    p = path((0.30, 0.10), start=start, limits=TipLimits(0.1, 0.05, 10.0, 10.0))
    assert p.sample(p.start_s).position == pytest.approx(start, abs=1e-12)
    assert p.sample(p.end_s).position[1] > math.pi
