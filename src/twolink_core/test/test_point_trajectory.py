"""joint_trajectory points interpolated as joint_trajectory_controller does, and refused
with the reason."""
import math

import pytest

from twolink_core.control.point_trajectory import PointTrajectory
from twolink_core.control.point_trajectory import segment_at
from twolink_core.control.point_trajectory import validate
from twolink_core.control.trajectory import ReferenceSample
from twolink_core.errors import InputError

JOINTS = ('joint1', 'joint2')
REST = ReferenceSample(0.0, (-1.0, 0.0), (0.0, 0.0), (0.0, 0.0))


def pts(*rows):
    return [dict(time_s=t, positions=q, velocities=v, accelerations=a) for t, q, v, a in rows]


@pytest.mark.parametrize('vel,acc,kind', [(None, None, 'linear'), ((0.1, -0.2), None, 'cubic'),
                                          ((0.1, -0.2), (0.5, 0.3), 'quintic')])
def test_segments_meet_every_point_with_its_values(vel, acc, kind):
    points = validate(JOINTS, pts((1.0, (-0.5, 0.5), vel, acc), (3.0, (0.0, 1.0), vel, acc)),
                      JOINTS, 6.3, 10.0)
    traj = PointTrajectory(2.0, REST, points)
    assert traj.kind == kind and traj.end_s == 5.0
    assert traj.sample(1.0).position == REST.position             # before the start
    for p in points:
        s = traj.sample(2.0 + p.time_s - 1e-12 if p is points[-1] else 2.0 + p.time_s)
        assert s.position == pytest.approx(p.positions, abs=1e-9)
        if kind != 'linear' and p is not points[-1]:
            assert s.velocity == pytest.approx(p.velocities, abs=1e-9)
        if kind == 'quintic' and p is not points[-1]:
            assert s.acceleration == pytest.approx(p.accelerations, abs=1e-9)
    end = traj.sample(9.0)
    assert end.position == (0.0, 1.0) and end.velocity == (0.0, 0.0)
    # the first segment starts where the reference was
    assert traj.sample(2.0).position == pytest.approx(REST.position, abs=1e-12)


def test_joint_order_follows_the_message():
    points = validate(('joint2', 'joint1'), pts((1.0, (0.3, -0.7), None, None)), JOINTS, 6.3,
                      10.0)
    assert points[0].positions == (-0.7, 0.3)


@pytest.mark.parametrize('names,rows,needle', [
    (('joint1', 'elbow'), [(1.0, (0, 0), None, None)], 'unknown joint'),
    (('joint1',), [(1.0, (0,), None, None)], 'must name each'),
    (JOINTS, [], 'empty'),
    (JOINTS, [(1.0, (0, 0), None, None), (1.0, (0, 0), None, None)], 'not after'),
    (JOINTS, [(2.0, (0, 0), None, None), (1.0, (0, 0), None, None)], 'not after'),
    (JOINTS, [(-1.0, (0, 0), None, None)], '>= 0'),
    (JOINTS, [(math.nan, (0, 0), None, None)], 'finite'),
    (JOINTS, [(1.0, (math.inf, 0), None, None)], 'not finite'),
    (JOINTS, [(1.0, (0,), None, None)], '1 values for 2 joints'),
    (JOINTS, [(1.0, (7.0, 0), None, None)], 'beyond the limit'),
    (JOINTS, [(1.0, (0, 0), (0, 50.0), None)], 'beyond the limit'),
    (JOINTS, [(1.0, (0, 0), (0, 0), None), (2.0, (0, 0), None, None)], 'some points'),
])
def test_bad_trajectories_are_refused_naming_the_field(names, rows, needle):
    with pytest.raises(InputError, match=needle):
        validate(names, pts(*rows), JOINTS, 6.3, 10.0)


def test_the_segment_search_picks_what_a_scan_from_the_start_picks():
    """PointTrajectory.sample finds its segment by bisection; on a point at time 0 (a tie
    with the start) and at every point and between, it gives what walking the points
    from the first did (the scan it replaced, here as the reference)."""
    rows = [(0.0, (-0.9, 0.1), (0.2, 0.0), (0.0, 0.0))]
    rows += [(0.1 * k, (-0.9 + 0.01 * k, 0.1 * math.sin(k)), (0.2, 0.0), (0.0, 0.1))
             for k in range(1, 40)]
    points = validate(JOINTS, pts(*rows), JOINTS, 6.3, 10.0)
    traj = PointTrajectory(1.0, REST, points)
    knots = traj._knots

    def scanned(t):
        tau = t - traj.start_s
        k = 0
        while k + 1 < len(knots) and knots[k + 1][0] <= tau:
            k += 1
        return k
    for t in [0.5, 1.0] + [1.0 + 0.05 * i for i in range(1, 90)]:
        tau = t - traj.start_s
        if tau >= knots[-1][0]:
            continue
        k = scanned(t)
        t0, q0, v0, a0 = knots[k]
        t1, q1, v1, a1 = knots[k + 1]
        if tau < 0.0 or t1 <= t0:
            want = tuple(q0)
        else:
            want = tuple(segment_at(tau - t0, t1 - t0, (q0[j], v0[j], a0[j]),
                                    (q1[j], v1[j], a1[j]), 'quintic')[0] for j in (0, 1))
        assert traj.sample(t).position == want, t
