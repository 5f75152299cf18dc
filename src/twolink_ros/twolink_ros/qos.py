"""QoS profiles of the graph (one place).

Loop topics are reliable, keep-last: a reliable publisher matches reliable *and*
best-effort subscribers, so the recorder, test probes and ``ros2 topic echo`` always match.
The depth absorbs bursts (a recorder falling behind for a moment loses nothing).
"""
from rclpy.qos import DurabilityPolicy
from rclpy.qos import HistoryPolicy
from rclpy.qos import QoSProfile
from rclpy.qos import ReliabilityPolicy

LOOP_DEPTH = 1000

LOOP = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=LOOP_DEPTH,
                  reliability=ReliabilityPolicy.RELIABLE,
                  durability=DurabilityPolicy.VOLATILE)
#: /clock: reliable so recorders match; rclpy's own time source subscribes best-effort.
CLOCK = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=LOOP_DEPTH,
                   reliability=ReliabilityPolicy.RELIABLE,
                   durability=DurabilityPolicy.VOLATILE)
#: A control input where only the newest sample matters (realtime controller): reliable,
#: so it matches the loop's writers, but one deep, so a backlog is dropped, not replayed.
LATEST = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                    reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.VOLATILE)
#: A state published once that late joiners must see (``plant/idle``): reliable, latched.
LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
