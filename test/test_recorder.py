"""The recorder: real rosbag2 bags, zero loss at the full rate, options, and recovery."""
from collections import Counter
import os
from pathlib import Path
import signal

import pytest
from sensor_msgs.msg import JointState
import yaml

from twolink_core import interfaces

pytestmark = pytest.mark.ros

LOOP = [interfaces.JOINT_STATES, interfaces.ENCODER_STATES, interfaces.REFERENCE,
        *interfaces.PWM, *interfaces.VOLTAGE, interfaces.CONTROLLER_TERMS]


def published_counts(session):
    """Each node's own count of what it published (logged at shutdown)."""
    counts = {}
    for proc in session.graph.nodes:
        for line in open(proc.log_path):
            if 'published:' in line:
                for item in line.split('published:')[1].strip().split(', '):
                    topic, n = item.rsplit('=', 1)
                    counts[topic] = int(n)
    return counts


def bag_counts_rosbags(bag):
    from rosbags.highlevel import AnyReader
    with AnyReader([Path(bag)]) as reader:
        return Counter(c.topic for c, _, _ in reader.messages())


def bag_counts_mcap(bag):
    from mcap_ros2.reader import read_ros2_messages
    counts = Counter()
    for mcap in sorted(Path(bag).glob('*.mcap')):
        for msg in read_ros2_messages(str(mcap)):
            counts[msg.channel.topic] += 1
    return counts


def record(make_session, tmp_path, seconds, args=(), overrides=()):
    bag = tmp_path / 'bag'
    session = make_session(record_to=str(bag), recorder_args=list(args),
                           overrides=list(overrides) + [f'plant.stop_after_s:={seconds}'])
    session.record(interfaces.JOINT_STATES, JointState)
    session.start()
    session.run_until_sim_time(seconds, timeout_s=180)
    session.settle_last_step()            # the plant idles, its last step answered
    codes = session.close()
    assert all(c == 0 for c in codes.values()), codes
    return bag, session


def test_zero_loss_at_full_rate_and_both_readers_agree(make_session, tmp_path):
    """Every loop topic at 1 kHz: the bag holds exactly what each publisher sent."""
    bag, session = record(make_session, tmp_path, 2.0)
    sent = published_counts(session)
    got = bag_counts_rosbags(bag)
    assert got == bag_counts_mcap(bag)                   # an independent reader agrees
    for topic in LOOP + [interfaces.CLOCK]:
        full = session.topic(topic)
        assert sent[full] >= 2000, (full, sent[full])
        assert got[full] == sent[full], (full, got[full], sent[full])
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['version'] == 9 and meta['storage_identifier'] == 'mcap'
    by_name = {t['topic_metadata']['name']: t['topic_metadata']
               for t in meta['topics_with_message_count']}
    js = by_name[session.topic(interfaces.JOINT_STATES)]
    assert js['type'] == 'sensor_msgs/msg/JointState'
    assert js['type_description_hash'].startswith('RIHS01_')
    assert js['offered_qos_profiles'][0]['reliability'] == 'reliable'


def test_topic_selection_split_and_zstd(make_session, tmp_path):
    args = ['recorder.regex:=joint_states$|/clock$', 'recorder.compression:=zstd',
            'recorder.max_bag_duration_s:=0.5']
    bag, session = record(make_session, tmp_path, 1.6, args=args)
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert len(meta['relative_file_paths']) >= 3               # split every 0.5 s
    assert all((bag / f).exists() for f in meta['relative_file_paths'])
    got = bag_counts_rosbags(bag)
    assert set(got) == {session.topic(interfaces.JOINT_STATES),
                        session.topic(interfaces.ENCODER_STATES), interfaces.CLOCK}
    assert sum(got.values()) == meta['message_count']
    sent = published_counts(session)
    assert got[session.topic(interfaces.JOINT_STATES)] == sent[session.topic(
        interfaces.JOINT_STATES)]
    raw = (bag / meta['relative_file_paths'][0]).read_bytes()
    assert b'zstd' in raw                                        # chunk compression


def writer_pid(session) -> int:
    """The recorder's bag writer process (its start-up log line names it)."""
    import re
    log = session.graph.node(interfaces.RECORDER_NODE).log_path
    found = re.search(r'bag writer: process (\d+)', open(log).read())
    assert found, 'the recorder did not name its bag writer process'
    return int(found[1])


def wait_for_exit(pid: int, timeout_s: float) -> None:
    """Until process ``pid`` (not a child of ours) has ended: its pidfd becomes readable."""
    import select
    try:
        fd = os.pidfd_open(pid)
    except ProcessLookupError:
        return
    try:
        assert select.select([fd], [], [], timeout_s)[0], f'process {pid} still running'
    finally:
        os.close(fd)


def start_then_kill(make_session, bag, which):
    """The lockstep graph recording, 4 s in, then SIGKILL of ``which`` (the recorder
    process, or its bag writer's); returns the session once the plant steps on without
    the recorder."""
    # the recorder in a process of its own (to kill it alone), the loop composed
    session = make_session(record_to=str(bag), arrangement=','.join((
        interfaces.RECORDER_NODE, '+'.join(interfaces.LOOP_NODES))))
    session.record(interfaces.JOINT_STATES, JointState)
    session.start()
    writer = writer_pid(session)
    session.run_until_sim_time(4.0, timeout_s=180)
    if which == 'recorder':
        session.graph.kill(interfaces.RECORDER_NODE, signal.SIGKILL)
    else:
        os.kill(writer, signal.SIGKILL)
    # the dead recorder holds the plant for at most timing.lockstep_timeout_s, or until
    # the plant sees it leave the graph (its DDS lease, or a recorder whose writer died
    # leaving it); either way the plant says so and steps on without it (waited for on
    # the plant's own word: the probe's latest stamp can lag the plant by more than the
    # allowed lag)
    plant_log_path = session.graph.node(interfaces.PLANT_NODE).log_path

    def released_by_the_plant():
        text = open(plant_log_path).read()
        return 'recorder made no progress' in text or 'the recorder left the graph' in text
    session.spin_until(released_by_the_plant, 60, 'the plant stepping on without the '
                       'recorder', allow_dead=True)
    released = session.now_ns(interfaces.JOINT_STATES)
    session.spin_until(lambda: session.now_ns(interfaces.JOINT_STATES) > released + 100_000_000,
                       60, 'the plant to step on without the recorder', allow_dead=True)
    return session, writer


def joint_state_stamps_ns(bag: Path) -> list[int]:
    from rosbags.highlevel import AnyReader
    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic == '/twolink/joint_states']
        stamps = [reader.deserialize(raw, c.msgtype).header.stamp
                  for c, _, raw in reader.messages(connections=conns)]
    return [s.sec * 10 ** 9 + s.nanosec for s in stamps]


def test_sigkill_of_the_recorder_its_writer_still_closes_the_bag(make_session, tmp_path):
    """The recorder's bag writer runs in a process of its own: when the recorder is
    killed, the writer writes what had been handed over and closes the bag properly
    (summary, metadata), a prefix of what was sent, readable by rosbags and mcap."""
    bag = tmp_path / 'bag'
    session, writer = start_then_kill(make_session, bag, 'recorder')
    wait_for_exit(writer, 60)
    session.close()
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    got = bag_counts_rosbags(bag)
    assert got == bag_counts_mcap(bag) and sum(got.values()) == meta['message_count']
    assert got['/twolink/joint_states'] > 3000           # 4 s at 1 kHz, less one batch
    ns = joint_state_stamps_ns(bag)
    assert ns == [k * 1_000_000 for k in range(len(ns))]
    assert 'stopped without closing' in open(
        session.graph.node(interfaces.RECORDER_NODE).log_path).read()


def test_sigkill_of_the_bag_writer_then_recover(make_session, tmp_path, cli):
    """A killed bag writer leaves its MCAP without a summary and no metadata; the
    recorder says why it stopped and leaves the graph, which goes on; `twolink bag
    recover` rebuilds the bag with every message up to the last chunk on disk (MCAP
    chunks are 1 MiB)."""
    bag = tmp_path / 'bag'
    session, _ = start_then_kill(make_session, bag, 'writer')
    recorder_log = session.graph.node(interfaces.RECORDER_NODE).log_path
    session.close()
    log = open(recorder_log).read()
    assert 'recording stopped' in log and 'bag not closed' in log
    assert not (bag / 'metadata.yaml').exists()
    res = cli('bag', 'recover', str(bag), '--json')
    assert res.returncode == 0, res.stderr
    import json
    report = json.loads(res.stdout)
    out = Path(report['output'])
    assert report['complete_chunks'] >= 1 and report['messages'] > 1000
    got = bag_counts_rosbags(out)
    assert sum(got.values()) == report['messages']
    assert got == bag_counts_mcap(out)
    # every message of every chunk that reached the disk (independent mcap reader)
    from test_bag_fuzz import complete_chunk_messages
    on_disk = sum(complete_chunk_messages(p) for p in sorted(bag.glob('*.mcap')))
    assert report['messages'] == on_disk
    # the recovered messages are a prefix of what was sent: joint_states stamps 0, 1, ... ms
    ns = joint_state_stamps_ns(out)
    assert ns == [k * 1_000_000 for k in range(len(ns))]
