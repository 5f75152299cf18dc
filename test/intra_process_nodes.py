"""Two nodes in one process with intra-process delivery on, as the container runs them
(test/test_intra_process.py starts this and reads the JSON line it prints last).

Node ``a`` publishes 100 Float64 samples on ``x`` (bytes), a latched sample and best-effort
ones; node ``b`` reads them raw, as objects, one deep and reliably. Before publishing, ``a``
waits for its matched subscriptions: ``b``'s, plus ``--remote N`` of other processes.
Then the two play ping-pong (a chain that never waits) while a 10 ms timer must still
get its turns."""
from __future__ import annotations

import argparse
import json
import sys

from twolink_ros import intra_process
from twolink_ros.process import use_intra_process


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument('--remote', type=int, default=0)
    args = parser.parse_args()
    if not use_intra_process(2):
        print(json.dumps({'error': 'intra-process delivery refused'}))
        return 1
    intra_process.install()
    import rclpy
    from rclpy.clock import Clock
    from rclpy.clock import ClockType
    from rclpy.qos import QoSProfile
    from rclpy.qos import ReliabilityPolicy
    from rclpy.task import Future
    from std_msgs.msg import Float64

    from twolink_core.wire.cdr import encode_float64
    from twolink_ros import qos
    from twolink_ros.process import make_executor
    rclpy.init()
    a = intra_process.IntraProcessNode('a')
    b = intra_process.IntraProcessNode('b')
    best_effort = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
    pub = a.create_publisher(Float64, 'x', qos.LOOP)
    latched = a.create_publisher(Float64, 'latched', qos.LATCHED)
    unreliable = a.create_publisher(Float64, 'unreliable', best_effort)
    got = {name: [] for name in ('raw', 'object', 'newest', 'latched', 'reliable_of_be',
                                 'be_of_be')}
    latched.publish(Float64(data=1.5))             # before its reader exists
    subs = [
        b.create_subscription(Float64, 'x', got['raw'].append, qos.LOOP, raw=True),
        b.create_subscription(Float64, 'x', lambda m: got['object'].append(m.data),
                              qos.LOOP),
        b.create_subscription(Float64, 'x', lambda m: got['newest'].append(m.data),
                              qos.LATEST),
        b.create_subscription(Float64, 'latched', lambda m: got['latched'].append(m.data),
                              qos.LATCHED),
        b.create_subscription(Float64, 'unreliable',
                              lambda m: got['reliable_of_be'].append(m.data), qos.LOOP),
        b.create_subscription(Float64, 'unreliable',
                              lambda m: got['be_of_be'].append(m.data), best_effort)]
    executor = make_executor()
    executor.add_node(a)
    executor.add_node(b)
    done = Future()
    counts = {}
    ping_pong = {'pings': 0, 'ticks': 0}
    ping = a.create_publisher(Float64, 'ping', qos.LOOP)
    pong = b.create_publisher(Float64, 'pong', qos.LOOP)
    b.create_subscription(Float64, 'ping', lambda m: pong.publish(m), qos.LOOP, raw=True)

    def on_pong(msg) -> None:
        ping_pong['pings'] += 1
        if not done.done():
            ping.publish(msg)
    a.create_subscription(Float64, 'pong', on_pong, qos.LOOP, raw=True)
    steady = Clock(clock_type=ClockType.STEADY_TIME)

    def tick() -> None:
        ping_pong['ticks'] += 1
        if ping_pong['ticks'] == 5:
            done.set_result(True)

    def start() -> None:
        if pub.get_subscription_count() < 3 + args.remote:
            return                               # b's three readers and the remote ones
        starter.cancel()
        counts['x_writer_matched'] = pub.get_subscription_count()
        counts['x_dds_matched_by_b'] = [s.get_publisher_count() for s in subs[:3]]
        counts['x_readers_matched'] = [b.matched_publishers(s) for s in subs[:3]]
        for i in range(100):
            pub.publish(encode_float64(float(i)))
        for value in (1.0, 2.0, 3.0):
            unreliable.publish(Float64(data=value))
        ping.publish(encode_float64(0.0))
        a.create_timer(0.01, tick, clock=steady)
    starter = a.create_timer(0.01, start, clock=steady)
    executor.spin_until_future_complete(done, timeout_sec=60.0)
    from twolink_core.wire.cdr import decode_float64
    result = {'raw': [decode_float64(m) for m in got['raw']],
              'raw_bytes_equal': all(m == encode_float64(float(i))
                                     for i, m in enumerate(got['raw'])),
              **{k: v for k, v in got.items() if k != 'raw'}, **counts, **ping_pong,
              'delivered': intra_process.active().delivered}
    print(json.dumps(result))
    sys.stdout.flush()
    a.destroy_node()
    b.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
