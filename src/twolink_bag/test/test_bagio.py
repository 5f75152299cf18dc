"""The bag writer (no ROS): what it writes is what rosbags' own writer writes."""
from pathlib import Path

from hypothesis import given
from hypothesis import settings
from hypothesis import strategies as st
import numpy as np
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer

from twolink_bag.bagio import BAG_VERSION
from twolink_bag.bagio import TYPESTORE
from twolink_bag.bagio import BagWriter
from twolink_bag.bagio import make_qos
from twolink_bag.bagio import minimal_cdr
from twolink_core.wire import cdr
from twolink_core.wire.cdr import encode_clock
from twolink_core.wire.cdr import encode_joint_state

JS = 'sensor_msgs/msg/JointState'
ARRAY = 'std_msgs/msg/Float64MultiArray'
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


def _generic_end(data, msgtype):
    """rosbags' own size of a message's minimal encoding (header included)."""
    end, _ = TYPESTORE.get_msgdef(msgtype).getsize_cdr_to_ros1(memoryview(data)[4:], 0, None,
                                                               0, TYPESTORE)
    return 4 + end


names = st.lists(st.text(max_size=12), max_size=4)
doubles = st.lists(st.floats(allow_nan=False), max_size=5)


@settings(max_examples=300, deadline=None)
@given(frame=st.text(max_size=9), name=names, position=doubles, velocity=doubles,
       effort=doubles, pad=st.binary(max_size=7))
def test_the_joint_state_end_is_the_one_rosbags_computes(frame, name, position, velocity,
                                                          effort, pad):
    """The recorder's lengths-only end of a JointState (cdr.joint_state_end) against
    rosbags' generic size function, on rosbags-serialized messages with up to 7 bytes of
    padding after them: minimal_cdr trims exactly that padding."""
    from rosbags.typesys.stores.ros2_jazzy import builtin_interfaces__msg__Time as Time
    from rosbags.typesys.stores.ros2_jazzy import sensor_msgs__msg__JointState as Js
    from rosbags.typesys.stores.ros2_jazzy import std_msgs__msg__Header as Header
    msg = Js(Header(Time(1, 2), frame), name, np.array(position, dtype=np.float64),
             np.array(velocity, dtype=np.float64), np.array(effort, dtype=np.float64))
    minimal = bytes(TYPESTORE.serialize_cdr(msg, 'sensor_msgs/msg/JointState'))
    assert cdr.joint_state_end(minimal) == _generic_end(minimal, JS) == len(minimal)
    assert minimal_cdr(minimal + pad, JS) == minimal


@settings(max_examples=200, deadline=None)
@given(labels=st.lists(st.text(max_size=6), max_size=3), data=doubles,
       pad=st.binary(max_size=7))
def test_the_multiarray_end_is_the_one_rosbags_computes(labels, data, pad):
    from rosbags.typesys.stores.ros2_jazzy import std_msgs__msg__Float64MultiArray as Arr
    from rosbags.typesys.stores.ros2_jazzy import std_msgs__msg__MultiArrayDimension as Dim
    from rosbags.typesys.stores.ros2_jazzy import std_msgs__msg__MultiArrayLayout as Layout
    msg = Arr(Layout([Dim(label, 2, 3) for label in labels], 1),
              np.array(data, dtype=np.float64))
    minimal = bytes(TYPESTORE.serialize_cdr(msg, ARRAY))
    assert cdr.float64_multiarray_end(minimal) == _generic_end(minimal, ARRAY) == len(minimal)
    assert minimal_cdr(minimal + pad, ARRAY) == minimal


def test_bytes_that_are_not_the_type_are_kept_as_they_are():
    raw = encode_joint_state(10 ** 6, ('joint1', 'joint2'), [0.1, 0.2])
    for cut in range(len(raw)):
        assert minimal_cdr(raw[:cut], JS) == raw[:cut]        # truncated: unchanged
    huge = raw[:16] + b'\xff\xff\xff\x7f' + raw[20:]            # a count past the end
    assert minimal_cdr(huge, JS) == huge
