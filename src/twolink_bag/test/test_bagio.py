"""The bag writer (no ROS): what it writes is what rosbags' own writer writes."""
from pathlib import Path

from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer

from twolink_bag.bagio import BAG_VERSION
from twolink_bag.bagio import TYPESTORE
from twolink_bag.bagio import BagWriter
from twolink_bag.bagio import make_qos
from twolink_core.wire.cdr import encode_clock
from twolink_core.wire.cdr import encode_joint_state

TOPICS = [(f'/arm/topic{i}', 'sensor_msgs/msg/JointState') for i in range(11)] + \
    [('/clock', 'rosgraph_msgs/msg/Clock')]


def messages(n):
    """(topic, stamp, bytes): every topic at every step, more than one MCAP chunk."""
    for k in range(n):
        for i, (topic, msgtype) in enumerate(TOPICS):
            raw = encode_clock(k * 10 ** 6) if msgtype.endswith('Clock') else \
                encode_joint_state(k * 10 ** 6, ('joint1', 'joint2'), [0.001 * k, -0.5 * i])
            yield topic, 10 ** 9 + k * 10 ** 6, raw


def test_the_bag_is_the_one_rosbags_writes_byte_for_byte(tmp_path):
    """BagWriter's faster MCAP path (one struct.pack a message, no per-message connection
    search) writes the same file and metadata as rosbags' Writer, over several chunks."""
    n = 1500                                  # 12 topics x 1500: more than 1 MiB
    ours = BagWriter(str(tmp_path / 'ours' / 'bag'))
    theirs = Writer(tmp_path / 'theirs' / 'bag', version=BAG_VERSION,
                    storage_plugin=StoragePlugin.MCAP)
    theirs.open()
    connections = {}
    for topic, msgtype in TOPICS:
        ours.add_topic(topic, msgtype, [make_qos(True)])
        connections[topic] = theirs.add_connection(topic, msgtype, typestore=TYPESTORE,
                                                   serialization_format='cdr',
                                                   offered_qos_profiles=[make_qos(True)])
    for topic, stamp, raw in messages(n):
        ours.write(topic, stamp, raw)
        theirs.write(connections[topic], stamp, raw)
    ours.close()
    theirs.close()
    mine, reference = (Path(tmp_path / name / 'bag' / 'bag.mcap') for name in ('ours', 'theirs'))
    assert mine.stat().st_size > 2 ** 20 + 1
    assert mine.read_bytes() == reference.read_bytes()
    meta = [(tmp_path / name / 'bag' / 'metadata.yaml').read_text()
            for name in ('ours', 'theirs')]
    assert meta[0] == meta[1]
