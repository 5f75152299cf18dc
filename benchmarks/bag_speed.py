#!/usr/bin/env python3
"""Benchmark of reading bags for analysis and of the recorder (prints figures only).

* analysis: a synthetic run of ``--minutes`` at 1 kHz (joint_states, encoder,
  reference, two PWM topics) read by ``twolink_analysis.bagread.read_bag``, against a
  plain rosbags ``AnyReader`` loop deserializing the same JointState messages;
* recorder: the highest rate at which a publisher's 1 kHz-style stream of JointState
  messages reaches the bag complete (recorder node, separate processes, no graph).
"""
from __future__ import annotations

import argparse
import os
from pathlib import Path
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np

from twolink_analysis.bagread import read_bag
from twolink_bag.bagio import TYPESTORE
from twolink_bag.bagio import BagWriter
from twolink_bag.bagio import make_qos

JS = 'sensor_msgs/msg/JointState'
F64 = 'std_msgs/msg/Float64'


def make_bag(path: Path, minutes: float) -> int:
    from rosbags.typesys.stores.ros2_jazzy import builtin_interfaces__msg__Time as Time
    from rosbags.typesys.stores.ros2_jazzy import sensor_msgs__msg__JointState as JointState
    from rosbags.typesys.stores.ros2_jazzy import std_msgs__msg__Float64 as Float64
    from rosbags.typesys.stores.ros2_jazzy import std_msgs__msg__Header as Header
    n = int(minutes * 60 * 1000)
    template = bytearray(TYPESTORE.serialize_cdr(JointState(
        header=Header(stamp=Time(sec=0, nanosec=0), frame_id=''), name=['joint1', 'joint2'],
        position=np.zeros(2), velocity=np.zeros(2), effort=np.zeros(2)), JS))
    f64 = bytearray(TYPESTORE.serialize_cdr(Float64(data=0.0), F64))
    writer = BagWriter(str(path))
    js_topics = ['/twolink/joint_states', '/twolink/encoder/joint_states', '/twolink/reference']
    f_topics = ['/twolink/joint1/pwm', '/twolink/joint2/pwm']
    for t in js_topics:
        writer.add_topic(t, JS, [make_qos(True, depth=1000)])
    for t in f_topics:
        writer.add_topic(t, F64, [make_qos(True, depth=1000)])
    from twolink_core.wire.cdr import joint_state_layout
    _, arrays = joint_state_layout(bytes(template))
    for k in range(n):
        stamp = k * 1_000_000
        template[4:12] = int(stamp // 10 ** 9).to_bytes(4, 'little') + \
            int(stamp % 10 ** 9).to_bytes(4, 'little')
        for (off, _n), values in zip(arrays.values(), ((np.sin(k * 1e-3), k * 1e-6),
                                                       (0.1, 0.2), (0.3, 0.4))):
            template[off:off + 16] = np.array(values).tobytes()
        data = bytes(template)
        for t in js_topics:
            writer.write(t, stamp, data)
        f64[8:16] = np.float64(k % 255).tobytes()
        for t in f_topics:
            writer.write(t, stamp, bytes(f64))
    writer.close()
    return n


def anyreader_rate(path: Path) -> tuple[float, int]:
    from rosbags.highlevel import AnyReader
    start = time.perf_counter()
    count = 0
    with AnyReader([path]) as reader:
        conns = [c for c in reader.connections if c.msgtype == JS]
        for conn, _, raw in reader.messages(connections=conns):
            reader.deserialize(raw, conn.msgtype)
            count += 1
    return count / (time.perf_counter() - start), count


def ours_rate(path: Path) -> tuple[float, int]:
    start = time.perf_counter()
    data = read_bag(str(path))
    count = sum(len(t) for t in data.topics.values())
    js = sum(len(t) for t in data.topics.values() if t.msgtype == JS)
    elapsed = time.perf_counter() - start
    return count / elapsed, js / elapsed


def recorder_rate(rates, seconds: float, domain: int) -> list[tuple[float, int, int]]:
    """(rate, sent, recorded) per rate, with the recorder in its own process."""
    from twolink_runner.processes import executable_path
    from twolink_runner.processes import graph_env
    out = []
    env = graph_env(domain)
    for rate in rates:
        tmp = tempfile.mkdtemp()
        bag = os.path.join(tmp, 'bag')
        rec = subprocess.Popen([executable_path('twolink_bag', 'recorder'), '--ros-args',
                                '-p', f'recorder.output:={bag}', '-p',
                                'recorder.regex:=/bench'], env=env, stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL)
        code = f'''
import time, rclpy, rclpy.duration
from sensor_msgs.msg import JointState
from rclpy.qos import QoSProfile, ReliabilityPolicy
rclpy.init()
n = rclpy.create_node('bench_pub')
pub = n.create_publisher(JointState, '/bench', QoSProfile(depth=1000,
                         reliability=ReliabilityPolicy.RELIABLE))
while pub.get_subscription_count() == 0:
    rclpy.spin_once(n, timeout_sec=0.05)
msg = JointState(name=['joint1', 'joint2'], position=[0.0, 0.0], velocity=[0.0, 0.0])
# one message acknowledged: the recorder's reader has matched this writer too (a match
# seen from the writer's side alone can still drop the first burst); it is counted
pub.publish(msg)
if not pub.wait_for_all_acked(rclpy.duration.Duration(seconds=30)):
    raise SystemExit('the recorder did not acknowledge a message in 30 s')
period, count, start = 1.0 / {rate}, int({rate} * {seconds}), time.perf_counter()
for k in range(count):
    msg.header.stamp.nanosec = k
    pub.publish(msg)
    while time.perf_counter() < start + (k + 1) * period:
        pass
pub.wait_for_all_acked()
print(count + 1)
'''
        sent = int(subprocess.run([sys.executable, '-c', code], env=env, capture_output=True,
                                  text=True, timeout=120).stdout.strip() or 0)
        # the publisher exited after every message was acknowledged: it is in the
        # recorder's reader, which the recorder empties into the bag when it stops
        rec.send_signal(2)
        rec.wait(timeout=30)
        got = sum(len(t) for t in read_bag(bag).topics.values()) if os.path.exists(
            os.path.join(bag, 'metadata.yaml')) else 0
        out.append((rate, sent, got))
        shutil.rmtree(tmp, ignore_errors=True)
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--minutes', type=float, default=10.0)
    parser.add_argument('--domain-id', type=int, default=98)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / 'run'
        t0 = time.perf_counter()
        steps = make_bag(path, args.minutes)
        print(f'bag: {args.minutes:g} min at 1 kHz, {5 * steps} messages '
              f'({3 * steps} JointState), written in {time.perf_counter() - t0:.1f} s')
        base, count = anyreader_rate(path)
        total, js = ours_rate(path)
        print(f'rosbags AnyReader deserialize loop: {base:,.0f} JointState msg/s ({count})')
        print(f'twolink read_bag: {total:,.0f} msg/s over all topics, {js:,.0f} JointState '
              f'msg/s = {js / base:.1f} x the AnyReader loop')
    for rate, sent, got in recorder_rate((1000, 2000, 5000, 10000), 3.0, args.domain_id):
        print(f'recorder at {rate} msg/s: sent {sent}, recorded {got}, lost {sent - got}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
