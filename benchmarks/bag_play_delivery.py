#!/usr/bin/env python3
"""How many of a bag's messages ``twolink bag play`` delivers to a probe that is already
subscribed (prints figures only; the pass/fail check is test/test_bag_play.py).

A bag written by rosbags (300 JointState messages on one topic) is played ``--plays``
times to one probe node, each play a fresh ``twolink bag play`` process, with the
defaults (wait for the probe's readers to be matched, then for every message to be
acknowledged) and, as the baseline in the same run, with both waits off
(``--wait-for-subscribers 0 --wait-for-all-acked -1``: publish as soon as the node is up
and exit at once, what a player that waits for time does when the time is too short).
"""
from __future__ import annotations

import argparse
import os
from pathlib import Path
import subprocess
import tempfile
import time

JS = 'sensor_msgs/msg/JointState'
TOPIC = '/bench/joint_states'


def write_bag(path: Path, n: int) -> None:
    from twolink_bag.bagio import BagWriter
    from twolink_bag.bagio import make_qos
    from twolink_core.wire.cdr import encode_joint_state
    writer = BagWriter(str(path))
    writer.add_topic(TOPIC, JS, [make_qos(True, depth=1000)])
    for k in range(n):
        writer.write(TOPIC, 10 ** 9 + k * 10 ** 6,
                     encode_joint_state(k * 10 ** 6, ('joint1', 'joint2'), [0.001 * k, 0.0]))
    writer.close()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--plays', type=int, default=20)
    parser.add_argument('--messages', type=int, default=300)
    parser.add_argument('--domain-id', type=int, default=77)
    args = parser.parse_args()
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile
    from rclpy.qos import ReliabilityPolicy
    from sensor_msgs.msg import JointState
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / 'bag'
        write_bag(bag, args.messages)
        context = Context()
        rclpy.init(context=context, domain_id=args.domain_id)
        node = rclpy.create_node('play_probe', context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        got = []
        node.create_subscription(JointState, TOPIC, lambda raw: got.append(raw),
                                 QoSProfile(depth=10_000,
                                            reliability=ReliabilityPolicy.RELIABLE), raw=True)
        env = dict(os.environ, ROS_DOMAIN_ID=str(args.domain_id))
        variants = {'defaults (wait for subscribers and acks)': [],
                    'baseline (no waits)': ['--wait-for-subscribers', '0',
                                            '--wait-for-all-acked', '-1']}
        try:
            for label, extra in variants.items():
                delivered, walls = [], []
                for _ in range(args.plays):
                    got.clear()
                    began = time.monotonic()
                    player = subprocess.Popen(['twolink', 'bag', 'play', str(bag), '--rate',
                                               '2', *extra], env=env,
                                              stderr=subprocess.DEVNULL)
                    while player.poll() is None:
                        executor.spin_once(timeout_sec=0.05)
                    walls.append(time.monotonic() - began)
                    # what reached the reader before the player exited, taken now
                    end = time.monotonic() + 1.0
                    while len(got) < args.messages and time.monotonic() < end:
                        executor.spin_once(timeout_sec=0.05)
                    delivered.append(len(got))
                whole = sum(1 for n in delivered if n == args.messages)
                walls.sort()
                print(f'{label}: every message in {whole} of {args.plays} plays; delivered '
                      f'min {min(delivered)} / median {sorted(delivered)[len(delivered) // 2]}'
                      f' of {args.messages}; wall per play median {walls[len(walls) // 2]:.2f} s')
        finally:
            node.destroy_node()
            rclpy.try_shutdown(context=context)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
