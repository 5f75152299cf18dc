"""The recorder writes the arm's /tf (from joint_states, as robot_state_publisher would)
and a latched /robot_description, so a bag shows the arm in Foxglove or RViz as is."""
import math

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores
from rosbags.typesys import get_typestore
from sensor_msgs.msg import JointState

from twolink_core import interfaces
from twolink_core.model import kinematics
from twolink_core.model.params import ArmParams

pytestmark = [pytest.mark.ros, pytest.mark.xdist_group('bag_transforms')]


RUN_S = 1.0


@pytest.fixture(scope='module')
def recorded_run(tmp_path_factory):
    """(bag path, joint_states the probe received) of one ``RUN_S`` lockstep run with the
    recorder: every test here only reads it (they share an xdist group, so one worker
    records it once)."""
    from conftest import next_domain_id

    from twolink_runner.session import GraphSession
    root = tmp_path_factory.mktemp('recorded_run')
    bag = root / 'bag'
    # the plant stops at RUN_S: the bag spans exactly [0, RUN_S] of graph time (a loop
    # left running while the session closes would add a moment of its own)
    session = GraphSession(domain_id=next_domain_id(), log_dir=str(root / 'logs'),
                           record_to=str(bag), overrides=[f'plant.stop_after_s:={RUN_S}'])
    try:
        states = session.record(interfaces.JOINT_STATES, JointState)
        session.start()
        session.run_until_sim_time(RUN_S, timeout_s=60)
        session.settle_last_step()
    finally:
        session.close()
    return bag, len(states)


def quat_angle(q):
    return 2.0 * math.atan2(q.z, q.w)


def test_bag_has_tf_at_100_hz_and_the_urdf_latched(recorded_run):
    bag, received = recorded_run
    assert received > 900
    arm = ArmParams()
    store = get_typestore(Stores.ROS2_JAZZY)
    with AnyReader([bag], default_typestore=store) as reader:
        topics = {c.topic: c for c in reader.connections}
        assert topics['/tf'].msgtype == 'tf2_msgs/msg/TFMessage'
        described = [c for c in reader.connections if c.topic == '/robot_description']
        assert described and 'transient_local' in str(described[0].ext.offered_qos_profiles
                                                      ).lower()
        states, tfs, urdf = {}, [], []
        wanted = [c for c in reader.connections if c.topic in (
            '/tf', '/robot_description',
            f'{interfaces.DEFAULT_NAMESPACE}/{interfaces.JOINT_STATES}')]
        for conn, _, raw in reader.messages(connections=wanted):
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.topic == '/tf':
                tfs.append(msg)
            elif conn.topic == '/robot_description':
                urdf.append(msg.data)
            elif conn.topic == f'{interfaces.DEFAULT_NAMESPACE}/{interfaces.JOINT_STATES}':
                stamp = msg.header.stamp.sec * 10 ** 9 + msg.header.stamp.nanosec
                states[stamp] = tuple(msg.position)
    assert len(urdf) == 1 and '<robot name="twolink">' in urdf[0]
    assert len(tfs) > 10
    stamps = [t.transforms[0].header.stamp.sec * 10 ** 9 + t.transforms[0].header.stamp.nanosec
              for t in tfs]
    assert np.all(np.diff(stamps) == 10_000_000)                 # 100 Hz of sim time
    for msg, stamp in zip(tfs, stamps):
        q1, q2 = states[stamp]
        base, elbow, tip = msg.transforms
        assert [(t.header.frame_id, t.child_frame_id) for t in msg.transforms] == [
            ('base_link', 'link1'), ('link1', 'link2'), ('link2', 'tip')]
        assert abs(quat_angle(base.transform.rotation) - q1) < 1e-12
        assert abs(quat_angle(elbow.transform.rotation) - q2) < 1e-12
        assert elbow.transform.translation.x == arm.link1_length_m
        assert tip.transform.translation.x == arm.link2_length_m
        # chaining the transforms gives the core's forward kinematics
        x, y = kinematics.forward(q1, q2, arm.link1_length_m, arm.link2_length_m)
        ex = arm.link1_length_m * math.cos(q1)
        ey = arm.link1_length_m * math.sin(q1)
        assert abs(ex + arm.link2_length_m * math.cos(q1 + q2) - x) < 1e-12
        assert abs(ey + arm.link2_length_m * math.sin(q1 + q2) - y) < 1e-12


def test_bag_info_reads_what_ros2_bag_info_prints(recorded_run, tmp_path, cli):
    import json
    bag, _ = recorded_run
    res = cli('bag', 'info', str(bag), '--json')
    assert res.returncode == 0, res.stderr
    info = json.loads(res.stdout)
    topics = {t['name']: t for t in info['topics']}
    assert info['storage'] == 'mcap' and info['start_ns'] == 0
    assert RUN_S <= info['duration_s'] < RUN_S + 0.1     # one time base: the graph's
    states = topics[f'{interfaces.DEFAULT_NAMESPACE}/{interfaces.JOINT_STATES}']
    assert states['type'] == 'sensor_msgs/msg/JointState' and states['count'] >= 1000
    assert states['offered_qos_profiles'][0]['reliability'] == 'reliable'
    assert topics['/robot_description']['offered_qos_profiles'][0]['durability'] == \
        'transient_local'
    assert info['messages'] == sum(t['count'] for t in info['topics'])
    text = cli('bag', 'info', str(bag))
    assert text.returncode == 0 and 'Topic: /tf | Type: tf2_msgs/msg/TFMessage' in text.stdout
    for bad in (tmp_path / 'none', tmp_path):
        res = cli('bag', 'info', str(bad))
        assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1, res.stderr


def test_replay_controller_identical_unchanged_and_reports_a_change(recorded_run, tmp_path,
                                                                    cli):
    """The regression check: the recorded run replayed through an unchanged controller
    gives the recorded PWM bit for bit; other gains depart, and where is reported."""
    import json
    bag, _ = recorded_run
    same = cli('bag', 'replay-controller', str(bag), '--json')
    assert same.returncode == 0, same.stderr
    out = json.loads(same.stdout)
    assert out['identical'] and out['samples'] >= 1000
    changed = cli('bag', 'replay-controller', str(bag), '--json',
                  '--set', 'controller.joint1.p:=30.0')
    out = json.loads(changed.stdout)
    j1, j2 = out['joints']['joint1'], out['joints']['joint2']
    assert not out['identical'] and j1['differing_samples'] > 0 and j1['max_abs_diff_counts'] > 1
    # saturated at 255 counts at first, the two gains agree until the command leaves the
    # limit; joint 2's controller is unchanged (the recorded samples are fed, not re-run)
    assert j1['first_difference_s'] is not None and j2['differing_samples'] == 0
    missing = cli('bag', 'replay-controller', str(tmp_path / 'none'))
    assert missing.returncode == 2 and len(missing.stderr.strip().splitlines()) == 1
