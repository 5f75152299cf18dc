"""The node behind ``twolink bag play``: one publisher per topic with the QoS its recorded
publishers offered, the recorded bytes published raw at their log times (scaled by the
rate), and ``/clock`` with the bag's time at ``--clock`` Hz, as ``ros2 bag play --clock``."""
from __future__ import annotations

import signal
import time

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy
from rclpy.qos import HistoryPolicy
from rclpy.qos import QoSProfile
from rclpy.qos import ReliabilityPolicy
from rosgraph_msgs.msg import Clock as ClockMsg

from twolink_bag.bagio import BagError
from twolink_bag.play import PlayOptions
from twolink_bag.play import bag_topics
from twolink_bag.play import schedule
from twolink_bag.recorder_node import get_message
from twolink_core.cdr import encode_clock


def play(path: str, options: PlayOptions, report=print) -> int:
    """Play the bag; returns the number of messages published. Ctrl-C stops cleanly."""
    options.check()
    topics, start_ns, _ = bag_topics(path, options.topics)
    rclpy.init(signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    stop = {'now': False}
    old = signal.signal(signal.SIGINT, lambda *_: stop.update(now=True))
    signal.signal(signal.SIGTERM, lambda *_: stop.update(now=True))
    node = rclpy.create_node('twolink_bag_player')
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    publishers = {}
    try:
        for t in topics:
            try:
                msg_class = get_message(t.msgtype)
            except (ImportError, AttributeError):
                report(f'skipping {t.name}: no Python type for {t.msgtype} here')
                continue
            qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=max(1, t.depth),
                             reliability=ReliabilityPolicy.RELIABLE if t.reliable
                             else ReliabilityPolicy.BEST_EFFORT,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL if t.transient_local
                             else DurabilityPolicy.VOLATILE)
            publishers[t.name] = node.create_publisher(msg_class, t.name, qos)
        clock_pub = node.create_publisher(ClockMsg, '/clock', 10) if options.clock_hz else None
        if not publishers:
            raise BagError(f'{path}: no topic that can be played here')
        executor.spin_once(timeout_sec=0.5)          # let discovery start
        began = time.monotonic()
        next_clock = 0.0
        sent = 0
        bag_ns = start_ns + int(options.start_offset_s * 1e9)
        for offset, topic, log_ns, raw in schedule(path, list(publishers), options):
            while not stop['now']:
                now = time.monotonic() - began
                if clock_pub is not None and now >= next_clock:
                    # the bag's time now: the next message's, less the wait still ahead
                    clock_ns = log_ns - int(max(0.0, offset - now) * options.rate * 1e9)
                    clock_pub.publish(encode_clock(max(bag_ns, clock_ns)))
                    next_clock += 1.0 / options.clock_hz
                wait = offset - now
                if wait <= 0:
                    break
                time.sleep(min(wait, 0.01))
            if stop['now']:
                break
            publishers[topic].publish(raw)
            bag_ns = log_ns
            sent += 1
        executor.spin_once(timeout_sec=0.2)          # let reliable writers flush
        return sent
    finally:
        signal.signal(signal.SIGINT, old)
        node.destroy_node()
        rclpy.try_shutdown()
