"""``twolink bag play``: a probe receives every message of the bag, in order, with the
recorded bytes, and /clock with the bag's time; bad input is one line, exit 2."""
import os
import subprocess
import time

import pytest

from twolink_bag.bagio import BagWriter
from twolink_bag.bagio import make_qos
from twolink_core.wire.cdr import decode_clock
from twolink_core.wire.cdr import encode_joint_state

pytestmark = pytest.mark.ros
JS = 'sensor_msgs/msg/JointState'


def write_bag(path, n=200):
    writer = BagWriter(str(path))
    writer.add_topic('/arm/joint_states', JS, [make_qos(True)])
    writer.add_topic('/arm/reference', JS, [make_qos(True)])
    sent = []
    for k in range(n):
        for topic, q in (('/arm/joint_states', [0.001 * k, -0.002 * k]),
                         ('/arm/reference', [0.5, 0.25])):
            raw = encode_joint_state(k * 10 ** 6, ('joint1', 'joint2'), q)
            writer.write(topic, 10 ** 9 + k * 10 ** 6, raw)
            sent.append((topic, raw))
    writer.close()
    return sent


def test_play_delivers_every_message_in_order_with_the_recorded_bytes(tmp_path, domain_id):
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile
    from rclpy.qos import ReliabilityPolicy
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    sent = write_bag(tmp_path / 'bag')
    context = Context()
    rclpy.init(context=context, domain_id=domain_id)
    node = rclpy.create_node('play_probe', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    got, clocks = [], []
    qos = QoSProfile(depth=10_000, reliability=ReliabilityPolicy.RELIABLE)
    for topic in ('/arm/joint_states', '/arm/reference'):
        node.create_subscription(JointState, topic,
                                 lambda raw, t=topic: got.append((t, bytes(raw))), qos,
                                 raw=True)
    node.create_subscription(Clock, '/clock', lambda raw: clocks.append(decode_clock(raw)),
                             10, raw=True)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
    player = subprocess.Popen(['twolink', 'bag', 'play', str(tmp_path / 'bag'), '--rate',
                               '2', '--clock', '50'], env=env, stderr=subprocess.PIPE,
                              text=True)
    try:
        # the player waits for this probe's readers and, before it exits, for their
        # acknowledgement of every message: what it published is then in the probe's
        # readers, taken by the spins below (bounded, never a guessed time)
        deadline = time.monotonic() + 60
        while player.poll() is None and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        while len(got) < len(sent) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
    finally:
        if player.poll() is None:
            player.kill()
        err = player.communicate()[1]
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    assert player.returncode == 0, err
    assert 'published 400 messages' in err
    # every message, in order on its topic, with the recorded bytes (across two topics the
    # order of callbacks for equal stamps is the middleware's)
    for topic in ('/arm/joint_states', '/arm/reference'):
        assert [r for t, r in got if t == topic] == [r for t, r in sent if t == topic]
    assert clocks and all(10 ** 9 <= c <= 10 ** 9 + 200 * 10 ** 6 for c in clocks)
    assert clocks == sorted(clocks)


@pytest.mark.parametrize('args,needle', [
    (['--rate', '0'], '--rate must be > 0'),
    (['--topics', '/nope'], 'no topic /nope'),
    (['--start-offset', '-1'], '--start-offset must be >= 0'),
    (['--wait-for-subscribers', '-1'], '--wait-for-subscribers must be in [0, 1000]'),
    (['--subscriber-timeout', '0'], '--subscriber-timeout must be > 0'),
    (['--delay', '-2'], '--delay must be >= 0'),
])
def test_bad_play_arguments_are_one_line_exit_2(tmp_path, cli, args, needle):
    write_bag(tmp_path / 'bag', n=5)
    res = cli('bag', 'play', str(tmp_path / 'bag'), *args)
    assert res.returncode == 2 and needle in res.stderr, res.stderr
    assert len(res.stderr.strip().splitlines()) == 1


def test_play_of_a_missing_bag(cli, tmp_path):
    res = cli('bag', 'play', str(tmp_path / 'none'))
    assert res.returncode == 2 and 'no such bag' in res.stderr


def test_play_with_nobody_listening_names_the_topics_and_plays_anyway(tmp_path, cli,
                                                                        domain_id):
    """No subscriber: the start gate times out naming every topic, the bag is played,
    and nothing waits for acknowledgements nobody will send."""
    write_bag(tmp_path / 'bag', n=5)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
    res = cli('bag', 'play', str(tmp_path / 'bag'), '--subscriber-timeout', '0.5', env=env)
    assert res.returncode == 0, res.stderr
    assert 'matched subscriber(s) on /arm/joint_states, /arm/reference: playing anyway' in \
        res.stderr, res.stderr
    assert 'published 10 messages' in res.stderr


def test_subscriber_wait_gate():
    """Go once every topic has the wanted matches and every reader the graph shows;
    a timeout names the topics still short; 0 wanted plays at once."""
    from twolink_bag.play import SubscriberWait
    gate = SubscriberWait(wanted=1, timeout_s=2.0, started=10.0)
    assert gate.poll({'/a': (0, 0), '/b': (1, 1)}, 10.5) == 'wait'
    assert gate.missing == ['/a']
    assert gate.poll({'/a': (1, 2), '/b': (1, 1)}, 11.0) == 'wait'      # a reader unmatched
    assert gate.poll({'/a': (2, 2), '/b': (1, 1)}, 11.5) == 'go'
    assert gate.poll({'/a': (0, 0), '/b': (0, 3)}, 12.0) == 'timeout'
    assert gate.missing == ['/a', '/b']
    assert SubscriberWait(0, 1.0, 0.0).poll({'/a': (0, 5)}, 0.0) == 'go'
