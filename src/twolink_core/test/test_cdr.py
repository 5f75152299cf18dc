"""The CDR codec of the loop's messages: round trips, rclpy agreement, garbage refused."""
import math

from hypothesis import given
from hypothesis import settings
from hypothesis import strategies as st
import pytest

from twolink_core.wire import cdr

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
names = st.lists(st.text(alphabet='abcjoint_12/', max_size=12), max_size=4)
stamps = st.integers(min_value=0, max_value=2 ** 31 * 10 ** 9 - 1)


@settings(max_examples=300, deadline=None)
@given(stamp=stamps, name=names, frame=st.text(alphabet='ab/_', max_size=6),
       arrays=st.lists(st.lists(finite, max_size=5), min_size=3, max_size=3))
def test_joint_state_round_trips_through_both_encoders(stamp, name, frame, arrays):
    raw = cdr.encode_joint_state(stamp, name, *arrays, frame_id=frame)
    back = cdr.decode_joint_state(raw)
    assert back == cdr.JointStateData(stamp, frame, tuple(name), *map(tuple, arrays))
    codec = cdr.JointStateCodec(name, frame)
    assert codec.encode(stamp, *arrays) == raw
    assert codec.decode(raw) == back
    assert cdr.joint_state_end(raw) == len(raw)           # the minimal encoding
    assert cdr.joint_state_end(raw + b'\x00' * 7) == len(raw)


@settings(max_examples=200, deadline=None)
@given(stamp=stamps, arrays=st.lists(st.lists(finite, min_size=2, max_size=2), min_size=3,
                                     max_size=3))
def test_rclpy_reads_what_we_write_and_we_read_what_it_writes(stamp, arrays):
    rclpy_serialization = pytest.importorskip('rclpy.serialization')
    from sensor_msgs.msg import JointState
    raw = cdr.JointStateCodec(('joint1', 'joint2')).encode(stamp, *arrays)
    msg = rclpy_serialization.deserialize_message(raw, JointState)
    assert [list(msg.position), list(msg.velocity), list(msg.effort)] == arrays
    assert msg.header.stamp.sec * 10 ** 9 + msg.header.stamp.nanosec == stamp
    theirs = rclpy_serialization.serialize_message(msg)
    assert cdr.decode_joint_state(theirs) == cdr.decode_joint_state(raw)


def _end_or_error(find, raw):
    try:
        return find(raw)
    except cdr.CdrError:
        return 'refused'


@settings(max_examples=200, deadline=None)
@given(messages=st.lists(st.tuples(
    stamps, st.sampled_from([('joint1', 'joint2'), ('joint2', 'joint1'), ('jointA', 'jointB'),
                             ('j1', 'j2', 'j3'), ()]),
    st.lists(st.lists(finite, max_size=3), min_size=3, max_size=3),
    st.integers(min_value=0, max_value=8), st.booleans()), min_size=1, max_size=12))
def test_the_remembered_layout_ends_every_message_where_the_walk_does(messages):
    """JointStateEnds (the recorder's, one per topic) against joint_state_end on a stream
    of mixed layouts, padded or cut short: the same end, or the same refusal."""
    ends = cdr.JointStateEnds()
    for stamp, name, arrays, extra, cut in messages:
        raw = cdr.encode_joint_state(stamp, name, *arrays)
        raw = raw[:len(raw) - 1 - extra % len(raw)] if cut else raw + b'\x00' * extra
        assert _end_or_error(ends, raw) == _end_or_error(cdr.joint_state_end, raw)


@settings(max_examples=300, deadline=None)
@given(data=st.binary(max_size=200))
def test_garbage_is_refused_never_crashes(data):
    for decode in (cdr.decode_joint_state, cdr.JointStateCodec(('joint1', 'joint2')).decode,
                   cdr.decode_float64, cdr.decode_clock, cdr.decode_float64_multiarray,
                   cdr.joint_state_end, cdr.float64_multiarray_end):
        try:
            decode(data)
        except cdr.CdrError:
            pass


def test_truncated_messages_are_refused_at_every_length():
    raw = cdr.encode_joint_state(123, ('joint1', 'joint2'), (1.0, 2.0), (3.0, 4.0))
    for n in range(len(raw)):               # minimal encoding: every byte is needed
        with pytest.raises(cdr.CdrError):
            cdr.decode_joint_state(raw[:n])
        with pytest.raises(cdr.CdrError):
            cdr.joint_state_end(raw[:n])


def test_scalars_clock_and_multiarray():
    for value in (0.0, -1.5, 1e300, math.inf):
        assert cdr.decode_float64(cdr.encode_float64(value)) == value
    assert cdr.decode_clock(cdr.encode_clock(5 * 10 ** 9 + 7)) == 5 * 10 ** 9 + 7
    assert cdr.header_stamp_ns(cdr.encode_clock(42)) == 42
    dims = [('term:a,b', 2, 4), ('joint:x,y', 2, 2)]
    enc = cdr.Float64MultiArrayEncoder(dims, 4)
    assert cdr.decode_float64_multiarray(enc.encode([1.0, 2.0, 3.0, 4.0])) == \
        (dims, 0, (1.0, 2.0, 3.0, 4.0))
    raw = enc.encode([1.0, 2.0, 3.0, 4.0])
    assert cdr.float64_multiarray_end(raw) == cdr.float64_multiarray_end(raw + b'\0' * 4) \
        == len(raw)
    with pytest.raises(cdr.CdrError):
        cdr.decode_clock(cdr.ENCAPSULATION + b'\x00\x00\x00\x00\xff\xff\xff\xff')
