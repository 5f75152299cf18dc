"""Intra-process delivery between composed nodes (twolink_ros.intra_process): the queue
and its QoS rules on their own, then two nodes in one process beside a reader in this
one (DDS still carries the topic out of the process, and never back into it)."""
from collections import namedtuple
import json
import os
import subprocess
import sys

import pytest
from rclpy.qos import DurabilityPolicy
from rclpy.qos import QoSProfile
from rclpy.qos import ReliabilityPolicy

from twolink_ros import intra_process
from twolink_ros import qos
from twolink_ros.fastdds import IGNORE_LOCAL
from twolink_ros.fastdds import PROFILE_VARIABLES
from twolink_ros.fastdds import composed_profile_file
from twolink_ros.fastdds import graph_profile_file
from twolink_ros.process import use_intra_process

HERE = os.path.dirname(__file__)
BEST_EFFORT = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
VOLATILE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def test_qos_matching_follows_dds():
    ok = intra_process.qos_compatible
    assert ok(qos.LOOP, qos.LOOP) and ok(qos.LOOP, BEST_EFFORT)
    assert not ok(BEST_EFFORT, qos.LOOP)                # a request above the offer
    assert ok(qos.LATCHED, qos.LOOP) and ok(qos.LATCHED, qos.LATCHED)
    assert not ok(VOLATILE, qos.LATCHED)


FakeSub = namedtuple('FakeSub', 'topic_name msg_type qos_profile raw callback')


class FakeTimer:
    def __init__(self):
        self.armed = False

    def reset(self):
        self.armed = True

    def cancel(self):
        self.armed = False


def _reader(profile, got, topic='/x'):
    return FakeSub(topic, bytes, profile, True, got.append)


def test_queue_keeps_order_depth_and_arms_the_drain_once():
    intra = intra_process.IntraProcess()
    intra._timer = FakeTimer()
    every, newest = [], []
    readers = [intra_process.LocalReader(_reader(qos.LOOP, every)),
               intra_process.LocalReader(_reader(qos.LATEST, newest))]
    for i in range(5):
        intra.queue(readers, bytes([i]), bytes)
    assert intra._timer.armed and every == []            # nothing runs inside publish
    intra.drain()
    assert every == [bytes([i]) for i in range(5)]
    assert newest == [bytes([4])]                        # depth 1: only the newest
    assert not intra._timer.armed and intra.delivered == 6


def test_drain_gives_the_executor_back_its_turn_in_an_endless_chain(monkeypatch):
    """A chain that never empties (lockstep) is drained in bounded turns."""
    intra = intra_process.IntraProcess()
    intra._timer = FakeTimer()
    readers = []
    reader = intra_process.LocalReader(FakeSub('/x', bytes, qos.LOOP, True,
                                               lambda m: intra.queue(readers, m, bytes)))
    readers.append(reader)
    clock = iter(range(10**6))
    monkeypatch.setattr(intra_process.time, 'monotonic', lambda: next(clock) * 1e-3)
    intra.queue(readers, b'0', bytes)
    intra.drain()
    assert 0 < intra.delivered < 1000 and intra._timer.armed    # more waits, timer stays


def test_composed_profile_adds_only_the_property():
    path = composed_profile_file()
    with open(path) as f:
        composed = f.read()
    with open(graph_profile_file()) as f:
        graph = f.read()
    assert IGNORE_LOCAL in composed and IGNORE_LOCAL not in graph
    assert composed.replace(IGNORE_LOCAL, '').split() == graph.split()
    assert composed_profile_file() == path                 # one file for every process


def test_intra_process_only_with_our_profile_and_several_nodes():
    ours = {PROFILE_VARIABLES[0]: graph_profile_file()}
    env = dict(ours)
    assert use_intra_process(2, env) and env[PROFILE_VARIABLES[0]] == composed_profile_file()
    env = dict(ours)
    assert not use_intra_process(1, env) and env == ours
    env = {**ours, 'TWOLINK_INTRA_PROCESS': '0'}
    assert not use_intra_process(3, env) and env[PROFILE_VARIABLES[0]] == ours[
        PROFILE_VARIABLES[0]]
    env = {PROFILE_VARIABLES[0]: '/home/me/my_profile.xml'}
    assert not use_intra_process(2, env) and env[PROFILE_VARIABLES[0]] == \
        '/home/me/my_profile.xml'


@pytest.mark.ros
def test_two_nodes_in_one_process_and_a_reader_outside(domain_id):
    """In the process: every sample once, in order, the same bytes; QoS as DDS would
    match and keep it; counts include the local ends while DDS matched none of them. Out
    of it: this process's reader gets every sample over DDS. A chain that never waits
    leaves timers their turns."""
    import rclpy
    from rclpy.node import Node
    from std_msgs.msg import Float64

    from twolink_core.wire.cdr import decode_float64
    from twolink_ros.process import make_executor
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    node = Node('outside', context=ctx)
    outside = []
    node.create_subscription(Float64, 'x', outside.append, qos.LOOP, raw=True)
    executor = make_executor(context=ctx)
    executor.add_node(node)
    env = {**os.environ, 'ROS_DOMAIN_ID': str(domain_id)}
    proc = subprocess.Popen([sys.executable, os.path.join(HERE, 'intra_process_nodes.py'),
                             '--remote', '1'], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)
    try:
        while len(outside) < 100 and proc.poll() is None:
            executor.spin_once(timeout_sec=0.1)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    assert proc.returncode == 0, err
    result = json.loads(out.strip().splitlines()[-1])
    assert result['raw'] == [float(i) for i in range(100)] and result['raw_bytes_equal']
    assert result['object'] == [float(i) for i in range(100)]
    assert result['newest'] == [99.0]
    assert result['latched'] == [1.5]
    assert result['reliable_of_be'] == [] and result['be_of_be'] == [1.0, 2.0, 3.0]
    assert result['x_writer_matched'] == 4                 # b's three, this process's one
    assert result['x_dds_matched_by_b'] == [0, 0, 0]       # DDS never delivers inside
    assert result['x_readers_matched'] == [1, 1, 1]
    assert result['ticks'] == 5 and result['pings'] > 0
    assert [decode_float64(m) for m in outside[:100]] == [float(i) for i in range(100)]
