"""What every twolink node shares: the canonical main, start-up errors, throttled warnings,
publisher counting and input-stall watching."""
from __future__ import annotations

import re
import sys
import time
from typing import Callable

import rclpy
from rclpy.exceptions import InvalidParameterTypeException
from rclpy.exceptions import InvalidParameterValueException
from rclpy.exceptions import ParameterException
from rclpy._rclpy_pybind11 import RCLError
from rclpy.executors import ExternalShutdownException
from rclpy.clock import Clock
from rclpy.clock import ClockType
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from twolink_core.errors import ParameterError
from twolink_ros.messages import MessageError
from twolink_ros.messages import StampGate

EXIT_BAD_PARAMETER = 2


class Throttled:
    """Warn at most once per ``period_s`` per key (so each distinct problem is shown)."""

    def __init__(self, node: Node, period_s: float = 2.0) -> None:
        self._node = node
        self._period = period_s
        self._last: dict[str, float] = {}
        self.counts: dict[str, int] = {}

    def warn(self, key: str, text: str) -> None:
        """Log ``text`` unless ``key`` was logged within the period; count every call."""
        self.counts[key] = self.counts.get(key, 0) + 1
        now = time.monotonic()
        if now - self._last.get(key, -1e9) >= self._period:
            self._last[key] = now
            suppressed = self.counts[key] - 1
            extra = f' ({suppressed} more since last report)' if suppressed > 0 else ''
            self._node.get_logger().warning(text + extra)
            self.counts[key] = 0

    def reject(self, topic: str, err: Exception) -> None:
        """Report a rejected message; throttled per topic and per kind of fault (the text
        with its numbers masked), so each distinct problem is reported."""
        kind = re.sub(r'[-+]?(\d+\.?\d*(e[-+]?\d+)?|nan|inf)', '#', str(err))
        self.warn(f'{topic}|{kind}', f'rejected {topic}: {err}')


def _failed_in_take(err: BaseException) -> bool:
    """Whether ``err`` came out of rclpy taking a message (not out of a callback)."""
    tb = err.__traceback__
    while tb is not None:
        if tb.tb_frame.f_code.co_name == '_take_subscription':
            return True
        tb = tb.tb_next
    return False


def _spin(executor: SingleThreadedExecutor, node: Node) -> None:
    """executor.spin(), but a message rclpy itself fails to take is dropped with a
    throttled error instead of ending the node. Under a flood, rclpy 7's take sometimes
    raises ``RuntimeError: Unable to convert call argument '0' to Python object``."""
    warn = Throttled(node)
    while rclpy.ok():
        try:
            executor.spin_once()
        except RuntimeError as err:
            if not rclpy.ok():
                return                                 # shutting down anyway
            if not _failed_in_take(err):
                raise                                  # a bug in a callback: fail loudly
            warn.warn('take', f'dropped an incoming message rclpy could not take: {err}')


def run_node(factory: Callable[[], Node], args: list[str] | None = None) -> int:
    """demo_nodes_py's main: init, spin, clean exit on Ctrl-C/SIGTERM; bad parameters
    stop the node with a message naming the parameter and exit status 2."""
    rclpy.init(args=args)
    node = None
    try:
        node = factory()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        _spin(executor, node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RCLError:
        # SIGINT/SIGTERM shut the context down while the executor was waiting; rclpy of
        # this version reports that as an RCLError rather than ExternalShutdownException.
        if rclpy.ok():
            raise
    except (ParameterError, InvalidParameterValueException, InvalidParameterTypeException,
            ParameterException) as err:
        sys.stderr.write(f'[FATAL] invalid parameter: {err}\n')
        sys.stderr.flush()
        return EXIT_BAD_PARAMETER
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


class CountingPublisher:
    """A publisher that counts what it sent (reported at shutdown, checked against bags)."""

    def __init__(self, publisher) -> None:
        self.publisher = publisher
        self.count = 0

    def publish(self, msg) -> None:
        self.publisher.publish(msg)
        self.count += 1

    def __getattr__(self, name):
        return getattr(self.publisher, name)


def report_published(node: Node, publishers, flush_s: float = 1.0) -> None:
    """At shutdown: give reliable readers (a recorder) up to ``flush_s`` to acknowledge
    the last messages, then log ``published: <topic>=<count>, ...`` (tests compare it
    with bag counts). Never called from a callback: waiting there would stall the loop."""
    from rclpy.duration import Duration
    for pub in publishers:
        try:
            pub.wait_for_all_acked(Duration(seconds=flush_s))
        except Exception:               # context already shut down: nothing to flush
            break
    counts = ', '.join(f'{p.topic_name}={p.count}' for p in publishers)
    node.get_logger().info(f'published: {counts}')


class CountingNode(Node):
    """A Node whose loop publishers count what they send; the counts are logged at
    shutdown (``published: topic=count, ...``), so tests can check a bag against them."""

    def __init__(self, name: str, **kwargs) -> None:
        self._published: list[CountingPublisher] = []
        super().__init__(name, **kwargs)

    def create_counted_publisher(self, msg_type, topic: str, qos_profile) -> CountingPublisher:
        """create_publisher, counted."""
        counted = CountingPublisher(self.create_publisher(msg_type, topic, qos_profile))
        self._published.append(counted)
        return counted

    def destroy_node(self) -> None:
        report_published(self, self._published)
        super().destroy_node()


class InputWatch:
    """Watches one input stream: warns when it stops after having flowed (its publisher
    died or stopped), says when it resumes, and warns when the topic has more publishers
    than the one expected (their messages could disturb the loop)."""

    def __init__(self, node: Node, topic: str, warn: Throttled, stall_s: float = 1.0,
                 expected_publishers: int = 1) -> None:
        self._node = node
        self._topic = topic
        self._warn = warn
        self._stall_s = stall_s
        self._expected = expected_publishers
        self._last: float | None = None
        self._stalled = False
        self._crowded = False
        node.create_timer(0.25, self._check, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def seen(self) -> None:
        """Call for every accepted message."""
        now = time.monotonic()
        if self._stalled:
            self._stalled = False
            self._node.get_logger().info(f'{self._topic}: messages again after '
                                         f'{now - self._last:.1f} s')
        self._last = now

    def _check(self) -> None:
        if self._last is not None:
            idle = time.monotonic() - self._last
            if idle > self._stall_s:
                self._stalled = True
                self._warn.warn(f'stall|{self._topic}', f'no {self._topic} for {idle:.1f} s '
                                '(publisher stopped or gone?): waiting')
        count = self._node.count_publishers(self._topic)
        if count > self._expected and not self._crowded:
            self._warn.warn(f'crowd|{self._topic}', f'{count} publishers on {self._topic}, '
                            f'expected {self._expected}: messages from the others can '
                            'disturb the loop')
        self._crowded = count > self._expected


class StampedInput:
    """One stamped input stream: parse, order gate (:class:`StampGate`), stall watch
    (:class:`InputWatch`) and throttled rejection in one place, for every node."""

    def __init__(self, node: Node, topic: str, warn: Throttled, period_ns: int,
                 field: str = 'header.stamp') -> None:
        self.topic = topic
        self.gate = StampGate(period_ns)
        self._watch = InputWatch(node, topic, warn)
        self._warn = warn
        self._field = field

    def accept(self, parse: Callable[[], tuple]) -> tuple | None:
        """``parse()`` -> (stamp_ns, payload); returns (verdict, stamp_ns, payload) for a
        new sample or a restart, ``None`` for a rejected message or a duplicate."""
        try:
            stamp, payload = parse()
            verdict = self.gate.check(stamp, self._field)
        except MessageError as err:
            self._warn.reject(self.topic, err)
            return None
        if verdict == 'duplicate':
            return None
        self._watch.seen()
        return verdict, stamp, payload
