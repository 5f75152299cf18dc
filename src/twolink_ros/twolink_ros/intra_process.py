"""Intra-process delivery: a message between two nodes of one process is handed over
directly, as rclcpp's intra-process communication does for composed components (rclpy has
none), while DDS still carries every topic to readers outside the process.

How it holds together:

* the process's Fast DDS participant ignores its own endpoints (the composed profile of
  :func:`twolink_ros.fastdds.use_graph_profile`), so DDS never delivers a message to a
  reader of the same process and nothing arrives twice; DDS still matches every reader
  and writer of other processes (a recorder or probe elsewhere, Foxglove, another host);
* every publisher of an :class:`IntraProcessNode` is a :class:`LocalPublisher`: its
  ``publish`` writes to DDS as before, then queues the message for each matching local
  subscription: same topic and type, compatible QoS (a best-effort writer never feeds a
  reliable reader, a volatile writer never a transient-local one, as DDS matching goes);
* each local reader keeps what DDS would keep: a KEEP_LAST reader of depth N holds the
  newest N (a realtime input of depth 1 gets only the newest sample); a transient-local
  reader that matches late gets the writer's last ``depth`` messages;
* a publisher on another thread (the serial bridge's device thread) queues under a
  lock with the drain's arming, so a message is never left waiting unarmed;
* the queue is drained by one executor timer (armed when the first message waits; the
  EventsExecutor has no guard conditions), in the order the messages were published,
  for at most :data:`DRAIN_BUDGET_S` per turn, so timers, services and DDS traffic keep
  their turns in a lockstep loop that never waits. A callback publishing only queues, so
  no callback ever runs inside another one;
* a raw subscription gets the bytes the writer published (or the serialized message);
  any other gets the message deserialized, as from DDS;
* matched counts include the local ends (``get_subscription_count``,
  :meth:`IntraProcess.publisher_count`), so the start handshake is unchanged.

Services between nodes of one such process do not work (the participant ignores its own
endpoints for them too); no twolink node calls another's service.
"""
from __future__ import annotations

from collections import deque
import threading
import time

from rclpy.clock import Clock
from rclpy.clock import ClockType
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.qos import DurabilityPolicy
from rclpy.qos import HistoryPolicy
from rclpy.qos import ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rclpy.serialization import serialize_message

#: longest a drain of the queue runs in one executor turn (lockstep never lets it empty)
DRAIN_BUDGET_S = 0.005
#: messages handed over between two looks at the clock
_CLOCK_EVERY = 32

_ACTIVE: IntraProcess | None = None


def active() -> IntraProcess | None:
    """The process's intra-process delivery, if it is on."""
    return _ACTIVE


def qos_compatible(writer, reader) -> bool:
    """Whether DDS would match a writer offering QoS ``writer`` with a reader asking
    ``reader`` (reliability and durability; the request must not exceed the offer)."""
    if reader.reliability == ReliabilityPolicy.RELIABLE and \
            writer.reliability != ReliabilityPolicy.RELIABLE:
        return False
    return not (reader.durability == DurabilityPolicy.TRANSIENT_LOCAL
                and writer.durability != DurabilityPolicy.TRANSIENT_LOCAL)


class LocalReader:
    """One local subscription's waiting messages, kept as its QoS history would."""

    __slots__ = ('subscription', 'raw', 'queue')

    def __init__(self, subscription) -> None:
        qos = subscription.qos_profile
        keep_last = qos.history != HistoryPolicy.KEEP_ALL
        self.subscription = subscription
        self.raw = subscription.raw
        self.queue: deque = deque(maxlen=max(1, qos.depth) if keep_last else None)


class LocalPublisher(Publisher):
    """A publisher that also hands each message to the matching subscriptions of its own
    process (:class:`IntraProcess`), after writing it to DDS for the readers of every
    other process. With none matched, a volatile writer skips DDS (a reader that
    matches later would not get what was sent before anyway): the DDS readers are
    counted from the publisher's matched events and from every
    :meth:`get_subscription_count`, which the start handshake calls."""

    intra: IntraProcess | None = None
    _readers: tuple[LocalReader, ...] = ()
    _generation = -1
    _history: deque | None = None
    #: DDS readers matched (other processes'), or -1 for "write to DDS always"
    remote_readers = -1

    def on_matched(self, status) -> None:
        """The publisher's matched event: DDS readers came or went."""
        if self.remote_readers >= 0:
            self.remote_readers = status.current_count

    def publish(self, msg) -> None:
        if self.remote_readers:
            super().publish(msg)
        intra = self.intra
        if intra is None:
            return
        if self._generation != intra.generation:
            intra.match(self)
        if self._history is not None:
            self._history.append(msg)
        if self._readers:
            intra.queue(self._readers, msg, self.msg_type)

    def get_subscription_count(self) -> int:
        """Matched subscriptions: DDS's (other processes) plus this process's."""
        count = super().get_subscription_count()
        if self.remote_readers >= 0:
            self.remote_readers = count
        if self.intra is not None:
            if self._generation != self.intra.generation:
                self.intra.match(self)
            count += len(self._readers)
        return count


class IntraProcess:
    """The local endpoints of one process and the queue between them."""

    def __init__(self) -> None:
        self.generation = 0                      #: bumped whenever an endpoint comes or goes
        self._publishers: list[LocalPublisher] = []
        self._readers: dict[int, LocalReader] = {}       # id(subscription) -> reader
        self._ready: deque[LocalReader] = deque()        # one entry per queued message
        self._timer = None
        self._armed = False
        self._lock = threading.Lock()            # queue vs drain's end; endpoint changes
        self.delivered = 0                       #: messages handed over so far

    # -- endpoints ----------------------------------------------------------------
    def add_publisher(self, publisher: LocalPublisher) -> None:
        publisher.intra = self
        if publisher.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL:
            # DDS keeps its history for late joiners of other processes: always written
            publisher._history = deque(maxlen=max(1, publisher.qos_profile.depth))
        else:
            publisher.remote_readers = Publisher.get_subscription_count(publisher)
        self._publishers.append(publisher)
        self.generation += 1

    def remove_publisher(self, publisher: LocalPublisher) -> None:
        if publisher in self._publishers:
            self._publishers.remove(publisher)
        publisher.intra = None
        self.generation += 1

    def add_subscription(self, subscription, node: Node) -> None:
        with self._lock:
            self._readers[id(subscription)] = LocalReader(subscription)
        if self._timer is None:
            self._timer = node.create_timer(0.0, self.drain,
                                            clock=Clock(clock_type=ClockType.STEADY_TIME))
            self._timer.cancel()
        self.generation += 1
        for publisher in self._publishers:
            if publisher._history:          # latched messages reach a late joiner now
                self.match(publisher)

    def remove_subscription(self, subscription) -> None:
        with self._lock:
            self._readers.pop(id(subscription), None)
        self.generation += 1

    def remove_node(self, node: Node) -> None:
        """Forget a node that is being destroyed (its endpoints, the drain's timer if it
        is that node's: nothing is handed over once the process stops spinning)."""
        for publisher in node.publishers:
            if isinstance(publisher, LocalPublisher) and publisher.intra is self:
                self.remove_publisher(publisher)
        for subscription in node.subscriptions:
            self.remove_subscription(subscription)
        if self._timer is not None and self._timer in node.timers:
            self._timer = None

    def match(self, publisher: LocalPublisher) -> None:
        """Find ``publisher``'s local readers; a transient-local reader new to it gets its
        history (a late joiner's latched messages)."""
        before = {id(r) for r in publisher._readers}
        with self._lock:
            candidates = list(self._readers.values())
        readers = tuple(r for r in candidates
                        if r.subscription.topic_name == publisher.topic_name
                        and r.subscription.msg_type is publisher.msg_type
                        and qos_compatible(publisher.qos_profile, r.subscription.qos_profile))
        publisher._readers = readers
        publisher._generation = self.generation
        if publisher._history:
            late = tuple(r for r in readers if id(r) not in before and
                         r.subscription.qos_profile.durability ==
                         DurabilityPolicy.TRANSIENT_LOCAL)
            for msg in publisher._history:
                if late:
                    self.queue(late, msg, publisher.msg_type)

    def publisher_count(self, subscription) -> int:
        """Matched publishers of a subscription: DDS's (other processes) plus this
        process's."""
        reader = self._readers.get(id(subscription))
        local = 0
        if reader is not None:
            for publisher in self._publishers:
                if publisher._generation != self.generation:
                    self.match(publisher)
                local += reader in publisher._readers
        return subscription.get_publisher_count() + local

    # -- delivery -----------------------------------------------------------------
    def queue(self, readers, msg, msg_type) -> None:
        """Queue ``msg`` for each of ``readers`` and arm the drain."""
        raw = msg if isinstance(msg, bytes) else None
        obj = None if raw is not None else msg
        items = []
        for reader in readers:
            if reader.raw:
                if raw is None:
                    raw = serialize_message(obj)
                items.append(raw)
            else:
                items.append(deserialize_message(raw, msg_type) if obj is None
                             else deserialize_message(serialize_message(obj), msg_type))
        with self._lock:
            for reader, item in zip(readers, items):
                reader.queue.append(item)
                self._ready.append(reader)
            if not self._armed and self._timer is not None:
                self._armed = True
                self._timer.reset()

    def drain(self) -> None:
        """Hand waiting messages to their callbacks in publication order, for at most
        :data:`DRAIN_BUDGET_S`; what is left waits for the timer's next turn."""
        ready = self._ready
        deadline = time.monotonic() + DRAIN_BUDGET_S
        handed = 0
        while ready:
            reader = ready.popleft()
            if not reader.queue:
                continue                 # dropped by the reader's depth, as DDS drops it
            reader.subscription.callback(reader.queue.popleft())
            handed += 1
            if handed % _CLOCK_EVERY == 0 and time.monotonic() > deadline:
                break
        self.delivered += handed
        with self._lock:
            if not ready:
                self._armed = False
                self._timer.cancel()

    def take_waiting(self, subscription) -> list:
        """The messages waiting for ``subscription`` now, taken (a node closing down takes
        what was sent to it, as from a DDS reader)."""
        reader = self._readers.get(id(subscription))
        if reader is None:
            return []
        waiting = list(reader.queue)
        reader.queue.clear()
        return waiting


def install() -> IntraProcess:
    """Turn intra-process delivery on for the nodes this process builds from now on."""
    global _ACTIVE
    _ACTIVE = IntraProcess()
    return _ACTIVE


def uninstall() -> None:
    global _ACTIVE
    _ACTIVE = None


class IntraProcessNode(Node):
    """A Node whose publishers and subscriptions take part in the process's
    intra-process delivery when it is on (:func:`install`); a plain Node otherwise."""

    def create_publisher(self, msg_type, topic, qos_profile, **kwargs):
        intra = _ACTIVE
        if intra is None or 'publisher_class' in kwargs:
            return super().create_publisher(msg_type, topic, qos_profile, **kwargs)
        callbacks = kwargs.pop('event_callbacks', None) or PublisherEventCallbacks()
        theirs = callbacks.matched
        holder: list[LocalPublisher] = []

        def matched(status) -> None:
            holder[0].on_matched(status)
            if theirs is not None:
                theirs(status)
        callbacks.matched = matched
        publisher = super().create_publisher(msg_type, topic, qos_profile,
                                             publisher_class=LocalPublisher,
                                             event_callbacks=callbacks, **kwargs)
        holder.append(publisher)
        intra.add_publisher(publisher)
        return publisher

    def create_subscription(self, msg_type, topic, callback, qos_profile, **kwargs):
        subscription = super().create_subscription(msg_type, topic, callback, qos_profile,
                                                   **kwargs)
        if _ACTIVE is not None:
            _ACTIVE.add_subscription(subscription, self)
        return subscription

    def destroy_publisher(self, publisher) -> bool:
        if isinstance(publisher, LocalPublisher) and publisher.intra is not None:
            publisher.intra.remove_publisher(publisher)
        return super().destroy_publisher(publisher)

    def destroy_subscription(self, subscription) -> bool:
        if _ACTIVE is not None:
            _ACTIVE.remove_subscription(subscription)
        return super().destroy_subscription(subscription)

    def destroy_node(self) -> None:
        if _ACTIVE is not None:
            _ACTIVE.remove_node(self)
        super().destroy_node()

    def matched_publishers(self, subscription) -> int:
        """``subscription``'s matched publishers, this process's included."""
        if _ACTIVE is None:
            return subscription.get_publisher_count()
        return _ACTIVE.publisher_count(subscription)

    def take_waiting(self, subscription) -> list:
        """What waits for ``subscription`` now: handed over locally, then from DDS."""
        from twolink_ros.rclpy_compat import take_waiting
        local = _ACTIVE.take_waiting(subscription) if _ACTIVE is not None else []
        return local + list(take_waiting(subscription))
