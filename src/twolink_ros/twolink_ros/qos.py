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


#: Fast DDS reads its XML profile from the first of these that is set (2.x, 3.x names)
PROFILE_VARIABLES = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')


def network_profile_file() -> str:
    """The installed ``twolink_bringup/config/fastdds_network.xml``: the graph's 50 ms
    writer heartbeat, what ROS QoS has no word for (see the file's comment)."""
    import os

    from ament_index_python.packages import get_package_share_directory
    return os.path.join(get_package_share_directory('twolink_bringup'), 'config',
                        'fastdds_network.xml')


def use_network_profile(env) -> None:
    """Point Fast DDS at :func:`network_profile_file` in ``env`` (a dict or
    ``os.environ``) unless the user named a profile already."""
    if not any(env.get(name) for name in PROFILE_VARIABLES):
        env[PROFILE_VARIABLES[0]] = network_profile_file()
