"""``twolink bag play``: what ``ros2 bag play`` does, without rosbag2. The schedule (which
message when, at a rate, from an offset, looped) and the start gate (wait for subscribers)
are ROS-free here; the player node in :mod:`twolink_bag.player` publishes the recorded
bytes with the recorded QoS."""
from __future__ import annotations

from collections.abc import Iterator
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from twolink_bag.bagio import BagError

NS_PER_S = 1_000_000_000


@dataclass(frozen=True)
class PlayTopic:
    name: str
    msgtype: str
    reliable: bool
    transient_local: bool
    depth: int


@dataclass(frozen=True)
class PlayOptions:
    rate: float = 1.0
    topics: tuple[str, ...] = ()          # empty: all
    loop: bool = False
    clock_hz: float = 0.0                 # 0: no /clock
    start_offset_s: float = 0.0
    #: before the first message, every played topic needs this many matched subscribers
    #: (0: play at once), and at least as many as the graph shows, within the timeout
    wait_for_subscribers: int = 1
    subscriber_timeout_s: float = 10.0
    delay_s: float = 0.0                  # then this long more (ros2 bag play --delay)
    #: at the end, wait this long for every reliable message to be acknowledged by every
    #: subscriber (0: without a bound, < 0: not at all; ros2 bag play --wait-for-all-acked)
    wait_for_all_acked_s: float = 5.0

    def check(self) -> None:
        if not (self.rate > 0.0 and self.rate < 1e6):
            raise BagError(f'--rate must be > 0, got {self.rate:g}')
        if not (0.0 <= self.clock_hz <= 1e5):
            raise BagError(f'--clock must be in [0, 100000] Hz, got {self.clock_hz:g}')
        if not (self.start_offset_s >= 0.0):
            raise BagError(f'--start-offset must be >= 0, got {self.start_offset_s:g}')
        if not (0 <= self.wait_for_subscribers <= 1000):
            raise BagError('--wait-for-subscribers must be in [0, 1000], got '
                           f'{self.wait_for_subscribers}')
        if not (self.subscriber_timeout_s > 0.0):
            raise BagError('--subscriber-timeout must be > 0, got '
                           f'{self.subscriber_timeout_s:g}')
        if not (0.0 <= self.delay_s < 1e6):
            raise BagError(f'--delay must be >= 0, got {self.delay_s:g}')
        if self.wait_for_all_acked_s != self.wait_for_all_acked_s:
            raise BagError('--wait-for-all-acked must be a number of milliseconds')


class SubscriberWait:
    """The player's start gate: every topic has ``wanted`` matched subscribers and at
    least as many as the graph knows of (a reader the graph shows but the writer has not
    matched yet would miss the first messages), or the timeout has passed.

    ``poll`` takes {topic: (matched by our writer, subscriptions the graph shows)} and the
    time; it answers 'wait', 'go' or 'timeout' (:attr:`missing` then names the topics)."""

    def __init__(self, wanted: int, timeout_s: float, started: float) -> None:
        self.wanted = wanted
        self.deadline = started + timeout_s
        self.missing: list[str] = []

    def poll(self, counts: dict[str, tuple[int, int]], now: float) -> str:
        self.missing = sorted(topic for topic, (matched, known) in counts.items()
                              if matched < max(self.wanted, known))
        if not self.missing or self.wanted == 0:
            return 'go'
        return 'timeout' if now >= self.deadline else 'wait'


def bag_topics(path: str, wanted: Sequence[str] = ()) -> tuple[list[PlayTopic], int, int]:
    """The bag's topics (those in ``wanted``, all if empty) with the QoS their publishers
    offered, and its start and end log times [ns]."""
    from rosbags.rosbag2 import Reader
    from rosbags.rosbag2.errors import ReaderError
    if not Path(path).exists():
        raise BagError(f'{path}: no such bag')
    try:
        with Reader(Path(path)) as reader:
            conns = {c.topic: c for c in reader.connections}
            start, end = reader.start_time, reader.end_time
    except (ReaderError, KeyError, ValueError, OSError) as err:
        raise BagError(f'{path}: not a readable bag ({" ".join(str(err).split())})') from None
    missing = [t for t in wanted if t not in conns]
    if missing:
        raise BagError(f'{path}: no topic {", ".join(missing)} (it has: '
                       f'{", ".join(sorted(conns))})')
    out = []
    for name, conn in sorted(conns.items()):
        if wanted and name not in wanted:
            continue
        offered = list(getattr(conn.ext, 'offered_qos_profiles', []) or [])
        reliable = bool(offered) and all(q.reliability.name == 'RELIABLE' for q in offered)
        durable = bool(offered) and all(q.durability.name == 'TRANSIENT_LOCAL'
                                        for q in offered)
        depth = max([q.depth for q in offered] + [10])
        out.append(PlayTopic(name, conn.msgtype, reliable or not offered, durable, depth))
    return out, start, end


def schedule(path: str, topics: Sequence[str], options: PlayOptions
             ) -> Iterator[tuple[float, str, int, bytes]]:
    """(wall offset [s] from the start, topic, log time [ns], raw CDR) in log-time order,
    from ``start_offset_s`` on, at ``rate``; again and again with ``loop``."""
    from rosbags.rosbag2 import Reader
    wanted = set(topics)
    lap = 0.0
    while True:
        with Reader(Path(path)) as reader:
            conns = [c for c in reader.connections if c.topic in wanted]
            first = reader.start_time + int(options.start_offset_s * NS_PER_S)
            last_offset = 0.0
            for conn, log_ns, raw in reader.messages(connections=conns, start=first):
                last_offset = (log_ns - first) / NS_PER_S / options.rate
                yield lap + last_offset, conn.topic, log_ns, bytes(raw)
        if not options.loop:
            return
        lap += last_offset + 1e-3
