"""The bag writer in a process of its own: the same bag as BagWriter, byte for byte, and
what happens when either end dies."""
import io
import json
import os
from pathlib import Path
import signal

import pytest
from test_bagio import TOPICS
from test_bagio import messages
import yaml

from twolink_bag.bagio import BagError
from twolink_bag.bagio import BagWriter
from twolink_bag.bagio import make_qos
from twolink_bag.writer_process import CONTROL
from twolink_bag.writer_process import RECORD_HEAD
from twolink_bag.writer_process import BackgroundBagWriter
from twolink_bag.writer_process import serve


def write_both(tmp_path, n, **options):
    """The same messages through BagWriter and BackgroundBagWriter; their two bags."""
    bags = tmp_path / 'direct' / 'bag', tmp_path / 'process' / 'bag'
    writers = BagWriter(str(bags[0]), **options), BackgroundBagWriter(str(bags[1]), **options)
    for writer in writers:
        for topic, msgtype in TOPICS:
            writer.add_topic(topic, msgtype, [make_qos(True)])
    for topic, stamp, raw in messages(n):
        for writer in writers:
            writer.write(topic, stamp, raw)
    paths = [writer.close() for writer in writers]
    assert paths == list(bags)
    assert dict(writers[0].counts) == dict(writers[1].counts)
    return bags


def files(bag: Path) -> dict:
    return {p.name: p.read_bytes() for p in sorted(bag.iterdir())}


def test_the_bag_is_the_one_bagwriter_writes_byte_for_byte(tmp_path):
    """Several MCAP chunks, every batch size boundary crossed: the same files."""
    direct, process = write_both(tmp_path, 1500)
    assert (direct / 'bag.mcap').stat().st_size > 2 ** 20
    assert files(direct) == files(process)


def test_split_and_zstd_run_in_the_writer_process(tmp_path):
    direct, process = write_both(tmp_path, 400, compression='zstd',
                                 max_size_bytes=200_000)
    assert files(direct) == files(process)
    meta = yaml.safe_load((process / 'metadata.yaml').read_text())
    assert len(meta['rosbag2_bagfile_information']['relative_file_paths']) > 1


def test_refused_at_once_as_bagwriter_refuses(tmp_path):
    (tmp_path / 'there').mkdir()
    with pytest.raises(BagError, match='exists already'):
        BackgroundBagWriter(str(tmp_path / 'there'))
    with pytest.raises(BagError, match='unknown compression'):
        BackgroundBagWriter(str(tmp_path / 'bag'), compression='lz4')
    writer = BackgroundBagWriter(str(tmp_path / 'bag'))
    with pytest.raises(BagError, match='unknown to the Jazzy typestore'):
        writer.add_topic('/x', 'no_pkg/msg/Nothing', [make_qos(True)])
    writer.close()


def records(commands_and_messages) -> bytes:
    import pickle
    out = b''
    for item in commands_and_messages:
        if isinstance(item[0], str):                  # a command, else (index, stamp, data)
            payload = pickle.dumps(item)
            out += RECORD_HEAD.pack(CONTROL, 0, len(payload)) + payload
        else:
            index, stamp, data = item
            out += RECORD_HEAD.pack(index, stamp, len(data)) + data
    return out


def test_the_writer_closes_the_bag_when_the_recorder_dies(tmp_path, capsys):
    """The pipe ends without a close (the recorder was killed, mid-record even): the
    writer process writes what it got and closes the bag properly."""
    bag = tmp_path / 'bag'
    sent = list(messages(30))
    names = [name for name, _ in TOPICS]
    stream = records([('open', str(bag), 'none', 0, 0)]
                     + [('topic', name, msgtype, [make_qos(True)]) for name, msgtype in TOPICS]
                     + [(names.index(t), stamp, raw) for t, stamp, raw in sent])
    reply = io.StringIO()
    assert serve(io.BytesIO(stream[:-5]), reply) == 0           # the last record cut short
    assert 'stopped without closing' in capsys.readouterr().err
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['message_count'] == len(sent) - 1
    assert '"counts"' in reply.getvalue()


def test_a_bad_stream_is_one_line_of_error(tmp_path):
    reply = io.StringIO()
    assert serve(io.BytesIO(records([(0, 0, b'xx')])), reply) == 2    # no bag opened
    assert 'error' in reply.getvalue()


def test_a_dead_writer_process_is_a_bag_error_naming_it(tmp_path):
    writer = BackgroundBagWriter(str(tmp_path / 'bag'))
    writer.add_topic('/clock', 'rosgraph_msgs/msg/Clock', [make_qos(True)])
    os.kill(writer.pid, signal.SIGKILL)
    with pytest.raises(BagError, match='writer process stopped'):
        for topic, stamp, raw in messages(10_000):
            if topic == '/clock':
                writer.write(topic, stamp, raw)
        writer.flush()
    with pytest.raises(BagError, match='writer process stopped'):
        writer.close()


def test_transforms_made_in_the_writer_process_are_the_recorders(tmp_path):
    """/tf and /robot_description from the joint states, made by the writer process
    (add_transforms), are the bytes BagTransforms writes in the recorder's thread."""
    from twolink_bag.transforms import BagTransforms
    from twolink_core.model.params import RobotParams
    robot = RobotParams()
    states = TOPICS[0][0]
    direct = BagWriter(str(tmp_path / 'direct' / 'bag'))
    process = BackgroundBagWriter(str(tmp_path / 'process' / 'bag'))
    made_here = BagTransforms(direct, robot, 100.0)
    process.add_transforms(states, robot, 100.0)
    for writer in (direct, process):
        for topic, msgtype in TOPICS:
            writer.add_topic(topic, msgtype, [make_qos(True)])
    for topic, stamp, raw in messages(300):
        for writer in (direct, process):
            writer.write(topic, stamp, raw)
        if topic == states:
            made_here.joint_states(stamp, raw)
    bags = [writer.close() for writer in (direct, process)]
    assert files(bags[0]) == files(bags[1])
    assert process.counts['/tf'] == made_here.written == 30
    assert dict(process.counts) == dict(direct.counts)


def test_a_bad_joint_state_costs_its_tf_only(tmp_path, capsys):
    """A joint_states message that does not decode is written as it came, without its
    /tf, and the writer process says so once (in the recorder's thread the recorder's
    throttled warning gives the same text)."""
    from twolink_bag.transforms import BagTransforms
    from twolink_core.model.params import RobotParams
    robot = RobotParams()
    states, msgtype = TOPICS[0]
    here = BagTransforms(BagWriter(str(tmp_path / 'here')), robot, 100.0)
    assert here.take(states, 0, b'\x00\x01\x00\x00bad').startswith(
        f'{states}: no /tf for a bad message (')
    assert here.written == 0
    bag = tmp_path / 'bag'
    stream = records([('open', str(bag), 'none', 0, 0),
                      ('topic', states, msgtype, [make_qos(True)]),
                      ('transforms', states, robot, 100.0, True, True),
                      (0, 0, b'\x00\x01\x00\x00bad'), (0, 1, b'\x00\x01\x00\x00bad'),
                      ('close',)])
    reply = io.StringIO()
    assert serve(io.BytesIO(stream), reply) == 0
    err = capsys.readouterr().err
    assert err.count('no /tf for a bad message') == 1
    counts = json.loads(reply.getvalue())['counts']
    assert counts == {states: 2, '/robot_description': 1}
