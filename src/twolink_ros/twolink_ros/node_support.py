"""What every twolink node shares inside the node: throttled warnings, publisher counting
(and the last flush), the start handshake's matched-counts service, ``/diagnostics``, and
its stamped inputs (order gate, stall watch). The process around the nodes (main,
executor, signals, priority) is :mod:`twolink_ros.process`."""
from __future__ import annotations

from collections.abc import Callable
from collections.abc import Sequence
import re
import time

import rclpy
from rclpy.clock import Clock
from rclpy.clock import ClockType
from rclpy.node import Node

from twolink_core.graph.health import WARN
from twolink_core.graph.health import ProblemLog
from twolink_core.graph.health import RateMeter
from twolink_core.wire.streams import StampGate
from twolink_ros.intra_process import IntraProcessNode
from twolink_ros.messages import MessageError
from twolink_ros.rclpy_compat import RCLError


class Throttled:
    """Warn at most once per ``period_s`` per key (so each distinct problem is shown);
    every report also goes to :attr:`log`, which the node's ``/diagnostics`` read."""

    def __init__(self, node: Node, period_s: float = 2.0) -> None:
        self._node = node
        self._period = period_s
        self._last: dict[str, float] = {}
        self.counts: dict[str, int] = {}
        self.log = ProblemLog()

    def warn(self, key: str, text: str, level: int = WARN) -> None:
        """Log ``text`` unless ``key`` was logged within the period; count every call.
        ``level``: what ``/diagnostics`` make of it (WARN, or ERROR for a safety stop)."""
        self.counts[key] = self.counts.get(key, 0) + 1
        now = time.monotonic()
        self.log.record(key, text, level, now)
        if now - self._last.get(key, -1e9) >= self._period:
            self._last[key] = now
            suppressed = self.counts[key] - 1
            extra = f' ({suppressed} more since last report)' if suppressed > 0 else ''
            self._node.get_logger().warning(text + extra)
            self.counts[key] = 0

    def rearm(self, key: str) -> None:
        """Log the next ``key`` at once (a new episode of a problem that had ended)."""
        self._last.pop(key, None)

    def reject(self, topic: str, err: Exception) -> None:
        """Report a rejected message; throttled per topic and per kind of fault (the text
        with its numbers masked), so each distinct problem is reported."""
        kind = re.sub(r'[-+]?(\d+\.?\d*(e[-+]?\d+)?|nan|inf)', '#', str(err))
        self.warn(f'{topic}|{kind}', f'rejected {topic}: {err}')


class CountingPublisher:
    """A publisher that counts what it sent (reported at shutdown, checked against bags)."""

    def __init__(self, publisher) -> None:
        self.publisher = publisher
        self.count = 0

    def publish(self, msg) -> None:
        try:
            self.publisher.publish(msg)
        except RCLError:
            # Ctrl-C / SIGTERM: rclpy's handler shuts the context down at once, and a
            # callback still running publishes into it; nothing can be sent any more
            if rclpy.ok():
                raise
            return
        self.count += 1

    def __getattr__(self, name):
        return getattr(self.publisher, name)


def flush_published(publishers, flush_s: float = 1.0) -> list[str]:
    """Give reliable readers (a recorder) up to ``flush_s`` in all to acknowledge the last
    messages of every writer in ``publishers``, all at once (a reader that died never
    acknowledges, and waiting for one writer after another gave each its own second);
    returns the topics still unacknowledged then. Never called from a callback: waiting
    there would stall the loop. Raises RCLError if the context is already shut down."""
    from rclpy.duration import Duration
    deadline = time.monotonic() + flush_s
    waiting = list(publishers)
    now = Duration(seconds=0)
    while True:
        waiting = [pub for pub in waiting if not pub.wait_for_all_acked(now)]
        left = deadline - time.monotonic()
        if not waiting or left <= 0.0:
            return [pub.topic_name for pub in waiting]
        # wait on the first writer's acknowledgements (an event), a slice at a time, so a
        # dead reader of one writer never keeps the others from being asked again
        waiting[0].wait_for_all_acked(Duration(seconds=min(FLUSH_SLICE_S, left)))


#: the longest :func:`flush_published` waits on one writer before asking all again
FLUSH_SLICE_S = 0.05


def report_published(node: Node, publishers, unacked: list[str] | None = None,
                     flush_s: float = 1.0) -> None:
    """At shutdown: log ``published: <topic>=<count>, ...`` (tests compare it with bag
    counts), after :func:`flush_published` unless the process already flushed every node
    (``unacked``: what was still unacknowledged then); a writer still unacknowledged is
    named."""
    if unacked is None:
        try:
            unacked = flush_published(publishers, flush_s)
        except RCLError as err:         # context shut down (not by our signals): no flush
            node.get_logger().warning(f'could not wait for acknowledgements: {err}')
            unacked = []
    if unacked:
        node.get_logger().warning(f'not acknowledged within {flush_s:g} s: '
                                  + ', '.join(unacked))
    counts = ', '.join(f'{p.topic_name}={p.count}' for p in publishers)
    node.get_logger().info(f'published: {counts}')


#: the start handshake's service: a Trigger whose reply message is a JSON object of this
#: node's loop writers and of its readers, {'writers': {topic: subscriptions matched},
#: 'readers': {topic: publishers matched}}
MATCHED_SERVICE = '~/matched_subscriptions'


class CountingNode(IntraProcessNode):
    """A Node whose loop publishers count what they send; the counts are logged at
    shutdown (``published: topic=count, ...``), so tests can check a bag against them.

    ``~/matched_subscriptions`` answers how many subscriptions each loop writer has
    matched, and how many publishers each of its readers has: a runner starts the loop
    only once every writer has matched every reader it knows of and every reader every
    writer (DDS matches each side on its own discovery message, so one side can match
    before the other: what is sent in between is lost). Composed with other nodes, its
    messages to them are handed over in the process (:mod:`twolink_ros.intra_process`),
    and the counts include those local ends."""

    def __init__(self, name: str, **kwargs) -> None:
        self._published: list[CountingPublisher] = []
        self._unacked: list[str] | None = None
        super().__init__(name, **kwargs)
        from std_srvs.srv import Trigger
        self.create_service(Trigger, MATCHED_SERVICE, self._on_matched_request)

    def _on_matched_request(self, request, response):
        import json
        response.success = True
        response.message = json.dumps({
            'writers': {p.topic_name: p.get_subscription_count() for p in self._published},
            'readers': {s.topic_name: self.matched_publishers(s) for s in self.subscriptions}})
        return response

    def create_counted_publisher(self, msg_type, topic: str, qos_profile) -> CountingPublisher:
        """create_publisher, counted."""
        counted = CountingPublisher(self.create_publisher(msg_type, topic, qos_profile))
        self._published.append(counted)
        return counted

    @property
    def counted_publishers(self) -> list[CountingPublisher]:
        """The writers this node counts, and flushes at shutdown."""
        return self._published

    def flushed(self, unacked: list[str]) -> None:
        """The process flushed this node's writers with its others'
        (:func:`twolink_ros.process.flush_nodes`); ``unacked``: the topics still
        unacknowledged then. :meth:`destroy_node` then only reports."""
        self._unacked = unacked

    def destroy_node(self) -> None:
        report_published(self, self._published, self._unacked)
        super().destroy_node()


class LiveFeed:
    """A node's share of the live view's feed (``timing.live_feed_hz``): for each stream
    it writes that the view shows (:data:`~twolink_core.interfaces.LIVE_STREAMS`), the
    first sample of each period of graph time, the same bytes, on ``live/<topic>``. Made
    where the stream is written, so the view (``twolink up --foxglove``, another process)
    takes tens of messages a second instead of every 1 kHz sample; nothing at all when
    the rate is 0 (the default)."""

    def __init__(self, node: Node, timing, streams: dict) -> None:
        """``streams``: {relative topic: message type} of the streams this node writes."""
        from twolink_core import interfaces
        from twolink_ros import qos
        self.period_ns = timing.live_feed_period_ns
        self._publishers = {} if not self.period_ns else {
            topic: node.create_publisher(msg_type, interfaces.live_topic(topic), qos.LIVE)
            for topic, msg_type in streams.items()}
        self._slots: dict[str, int] = {}

    def offer(self, topic: str, stamp_ns: int, data: bytes) -> None:
        """``data`` was just published on ``topic`` for graph time ``stamp_ns``: copy it
        to the feed if it is the first of its period (a restart, time going back, is a
        new period too)."""
        if not self.period_ns:
            return
        slot = stamp_ns // self.period_ns
        if self._slots.get(topic) != slot:
            self._slots[topic] = slot
            try:
                self._publishers[topic].publish(data)
            except RCLError:
                if rclpy.ok():
                    raise


class NodeDiagnostics:
    """``/diagnostics`` of a node, once a second (diagnostic_updater's convention: a
    DiagnosticArray with one status per task, named ``<node>: <task>``):

    * ``problems``: the worst level of what the node reported within the window (rejected
      inputs by reason, stalled inputs, watchdog trips...), the latest texts, and every
      kind's count so far; back to OK one window after the last report;
    * ``output``: messages per second on each topic it publishes, plus what ``status()``
      adds as (level, message, values) - loop rate, late steps, watchdog state.
    """

    WINDOW_S = 2.5

    def __init__(self, node: Node, warn: Throttled, status: Callable | None = None,
                 published: Sequence = (), hardware_id: str = 'twolink') -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        self._node = node
        self._warn = warn
        self._status = status
        self._published = published
        self._hardware_id = hardware_id
        self._rates = RateMeter()
        self._tasks: list[tuple[str, Callable, str]] = []
        self._pub = node.create_publisher(DiagnosticArray, '/diagnostics', 10)
        node.create_timer(1.0, self.publish, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def add_task(self, name: str, status: Callable, hardware_id: str | None = None) -> None:
        """One more task: ``status()`` -> (level, message, values), as ``<node>: name``."""
        self._tasks.append((name, status, hardware_id or self._hardware_id))

    def statuses(self, now: float) -> list[tuple[str, int, str, dict, str]]:
        """(task, level, message, values, hardware id) of every task now."""
        log = self._warn.log
        active = log.active(now, self.WINDOW_S)
        text = '; '.join(p.text for _, p in active[:3]) or 'no problems'
        problems = ('problems', log.level(now, self.WINDOW_S), text,
                    {key: str(p.count) for key, p in log.problems.items()}, self._hardware_id)
        rates = self._rates.update({p.topic_name: p.count for p in self._published}, now)
        values = {f'{topic} [msg/s]': f'{rate:.1f}' for topic, rate in rates.items()}
        level, message = 0, 'running'
        if self._status is not None:
            level, message, extra = self._status()
            values.update({k: str(v) for k, v in extra.items()})
        out = [problems, ('output', level, message, values, self._hardware_id)]
        for name, status, hardware_id in self._tasks:
            level, message, values = status()
            out.append((name, level, message, {k: str(v) for k, v in values.items()},
                        hardware_id))
        return out

    def publish(self) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from diagnostic_msgs.msg import DiagnosticStatus
        from diagnostic_msgs.msg import KeyValue
        msg = DiagnosticArray()
        msg.header.stamp = self._node.get_clock().now().to_msg()
        for task, level, message, values, hardware_id in self.statuses(time.monotonic()):
            msg.status.append(DiagnosticStatus(
                level=bytes([level]), name=f'{self._node.get_name()}: {task}',
                message=message, hardware_id=hardware_id,
                values=[KeyValue(key=k, value=v) for k, v in values.items()]))
        try:
            self._pub.publish(msg)
        except RCLError:
            if rclpy.ok():
                raise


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
                 field: str = 'header.stamp', max_gap_steps: int = 0) -> None:
        self.topic = topic
        self.gate = StampGate(period_ns, max_gap_steps=max_gap_steps)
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
