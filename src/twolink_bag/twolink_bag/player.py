"""The node behind ``twolink bag play``: one publisher per topic with the QoS its recorded
publishers offered (and a history of at least :data:`MIN_HISTORY_DEPTH`), the recorded
bytes published raw at their log times (scaled by the rate), and ``/clock`` with the
bag's time at ``--clock`` Hz, as ``ros2 bag play --clock``.

It waits on events, never for a guessed time: before the first message until every topic's
publisher has matched its subscribers (:class:`twolink_bag.play.SubscriberWait`), and at
the end until every subscriber has acknowledged every reliable message
(``Publisher.wait_for_all_acked``); a timeout of either names the topics."""
from __future__ import annotations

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
from twolink_bag.play import SubscriberWait
from twolink_bag.play import bag_topics
from twolink_bag.play import schedule
from twolink_bag.recorder_node import get_message
from twolink_core.wire.cdr import encode_clock
from twolink_ros.fastdds import use_graph_profile
from twolink_ros.process import StopSignals

#: The history each player writer keeps, at least: a bag records no writer's depth
#: (rosbag2 stores 0), and a reliable writer keeping only its newest message loses every
#: one a subscriber misses, which reliability would resend: the messages it sends between
#: matching a subscriber and that subscriber matching it in turn (seen: the first 90 of
#: 200, once in about twenty suite runs, its process busy beside another test), or a
#: packet dropped under load.
MIN_HISTORY_DEPTH = 1000


def play(path: str, options: PlayOptions, report=print) -> int:
    """Play the bag; returns the number of messages published. Ctrl-C stops cleanly."""
    options.check()
    topics, start_ns, _ = bag_topics(path, options.topics)
    # the graph's Fast DDS profile unless the user named one: its 50 ms writer heartbeat
    # asks readers for the acknowledgement the end of a play waits for (Fast DDS's 3 s
    # default took a play of 300 messages from 1.5 s to 4.4 s)
    use_graph_profile()
    rclpy.init(signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    stop = StopSignals().install()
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
            qos = QoSProfile(history=HistoryPolicy.KEEP_LAST,
                             depth=max(MIN_HISTORY_DEPTH, t.depth),
                             reliability=ReliabilityPolicy.RELIABLE if t.reliable
                             else ReliabilityPolicy.BEST_EFFORT,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL if t.transient_local
                             else DurabilityPolicy.VOLATILE)
            publishers[t.name] = node.create_publisher(msg_class, t.name, qos)
        clock_pub = node.create_publisher(ClockMsg, '/clock', 10) if options.clock_hz else None
        if not publishers:
            raise BagError(f'{path}: no topic that can be played here')
        wait_for_subscribers(node, executor, publishers, options, stop, report)
        if options.delay_s > 0.0:
            until = time.monotonic() + options.delay_s
            while not stop and time.monotonic() < until:
                executor.spin_once(timeout_sec=min(0.05, until - time.monotonic()))
        began = time.monotonic()
        next_clock = 0.0
        sent = 0
        bag_ns = start_ns + int(options.start_offset_s * 1e9)
        for offset, topic, log_ns, raw in schedule(path, list(publishers), options):
            while not stop:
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
            if stop:
                break
            publishers[topic].publish(raw)
            bag_ns = log_ns
            sent += 1
        wait_for_acks(publishers, topics, options.wait_for_all_acked_s, stop, report)
        return sent
    finally:
        stop.restore()
        node.destroy_node()
        rclpy.try_shutdown()


def wait_for_subscribers(node, executor, publishers: dict, options: PlayOptions, stop: StopSignals,
                         report) -> None:
    """Until every publisher has matched ``--wait-for-subscribers`` readers and every
    reader the graph shows on its topic; on the timeout, one line naming the topics."""
    gate = SubscriberWait(options.wait_for_subscribers, options.subscriber_timeout_s,
                          time.monotonic())
    while not stop:
        counts = {topic: (pub.get_subscription_count(), node.count_subscribers(topic))
                  for topic, pub in publishers.items()}
        verdict = gate.poll(counts, time.monotonic())
        if verdict == 'go':
            return
        if verdict == 'timeout':
            report(f'after {options.subscriber_timeout_s:g} s, fewer than '
                   f'{options.wait_for_subscribers} matched subscriber(s) on '
                   f'{", ".join(gate.missing)}: playing anyway')
            return
        executor.spin_once(timeout_sec=0.01)


def wait_for_acks(publishers: dict, topics, timeout_s: float, stop: StopSignals, report) -> None:
    """Until every subscriber acknowledged every reliable message (0: no bound, < 0: no
    wait); on the timeout, one line naming the topics still unacknowledged."""
    from rclpy.duration import Duration
    if timeout_s < 0.0:
        return
    reliable = {t.name for t in topics if t.reliable}
    pending = [name for name in publishers if name in reliable]
    deadline = time.monotonic() + timeout_s
    while pending and not stop:
        left = 0.1 if timeout_s == 0.0 else min(0.1, deadline - time.monotonic())
        if left <= 0.0:
            report(f'after {timeout_s:g} s, messages not acknowledged by every '
                   f'subscriber on {", ".join(pending)}')
            return
        pending = [name for name in pending
                   if not publishers[name].wait_for_all_acked(Duration(seconds=left))]
