"""QoS profiles of the graph (one place).

Loop topics are reliable, keep-last: a reliable publisher matches reliable *and*
best-effort subscribers, so the recorder, test probes and ``ros2 topic echo`` always match.
The depth absorbs bursts: a reader (a recorder, a probe) that falls behind for a moment
loses nothing. 10,000 samples are 4 s of a 2,500 steps/s lockstep loop: a reader starved
of CPU that long (measured: probes beside realtime processes at SCHED_FIFO, with the old
1,000, lost 1-13 % of a run) catches up once the 50 ms heartbeat of the graph's Fast DDS
profile (:mod:`twolink_ros.fastdds`) tells it what it missed. The price, measured: when a
killed reader's lease expires, Fast DDS drops its place in each writer's history at a cost
that grows with the square of the samples it held, and one publish() waits for it (about
229 ms at 10,000; 54 ms at 5,000; under 20 ms at 3,000): the graph's 3 s lease keeps that
to at most 3 s of samples. A depth of 3,000 was tried and let probes lose more.
"""
from rclpy.qos import DurabilityPolicy
from rclpy.qos import HistoryPolicy
from rclpy.qos import QoSProfile
from rclpy.qos import ReliabilityPolicy

LOOP_DEPTH = 10_000

LOOP = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=LOOP_DEPTH,
                  reliability=ReliabilityPolicy.RELIABLE,
                  durability=DurabilityPolicy.VOLATILE)
#: /clock: reliable so recorders match; rclpy's own time source subscribes best-effort.
CLOCK = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=LOOP_DEPTH,
                   reliability=ReliabilityPolicy.RELIABLE,
                   durability=DurabilityPolicy.VOLATILE)
#: A realtime loop input, where only the newest sample matters (every loop reader): reliable,
#: so it matches the loop's writers, but one deep, so a backlog is dropped, not replayed.
LATEST = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                    reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.VOLATILE)


def loop_input(mode: str) -> QoSProfile:
    """A loop node's input for ``timing.mode``: lockstep takes every sample (:data:`LOOP`);
    realtime only the newest (:data:`LATEST`), so a backlog after a stall is skipped, not
    replayed, and nothing queued behind it (a watchdog's timer) waits for it."""
    return LOOP if mode == 'lockstep' else LATEST


#: A state published once that late joiners must see (``plant/idle``): reliable, latched.
LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: A state that changes now and then, every change to be seen by every reader
#: (``plant/tip_wrench``): reliable and latched like :data:`LATCHED`, but a writer one
#: deep replaces a change its readers have not acknowledged yet with the next (seen once
#: in a fresh-clone suite run: the end of a scripted push, 100 ms of graph time before
#: the next message's push, never reached the probe); a late joiner gets the last
#: changes, in order, the last one in force.
CHANGES = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: The live view's decimated feed (``live/<topic>``, tens of messages a second): reliable,
#: so every kind of reader matches; a short history, for a reader that stalls a moment.
LIVE = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                  reliability=ReliabilityPolicy.RELIABLE,
                  durability=DurabilityPolicy.VOLATILE)
