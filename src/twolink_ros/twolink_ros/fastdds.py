"""The graph's Fast DDS settings: the profile ``twolink_bringup/config/fastdds_graph.xml``
(what ROS QoS has no word for: a 50 ms writer heartbeat, a 3 s participant lease, reader
resource limits that honour the depth; see the file's comment). Every twolink process
points Fast DDS at it before ROS starts, unless the user named their own. The transports
are Fast DDS's defaults: shared memory between processes on one host, UDP otherwise.
(Until 2026-12-20 every process also set ``FASTDDS_BUILTIN_TRANSPORTS=UDPv4`` to keep
off shared memory; measured then, the Fast DDS 2.14 of these wheels ignores it: the same
threads, shared-memory receive threads among them, and the same 6 UDP datagrams in 3 s
of a 1 kHz JointState stream between two processes, set or not.) No rclpy here: the
command line imports this before it knows whether it will start ROS at all."""
from __future__ import annotations

import os

#: Fast DDS reads its XML profile from the first of these that is set (2.x, 3.x names)
PROFILE_VARIABLES = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')
PROFILE_NAME = 'fastdds_graph.xml'


def graph_profile_file() -> str:
    """The installed profile's path."""
    from ament_index_python.packages import get_package_share_directory
    return os.path.join(get_package_share_directory('twolink_bringup'), 'config',
                        PROFILE_NAME)


def use_graph_profile(env=None) -> None:
    """Point Fast DDS at :func:`graph_profile_file` in ``env`` (a dict; default
    ``os.environ``, before this process starts ROS) unless a profile is named already.
    Without twolink_bringup installed (a core-only install), Fast DDS keeps its
    defaults."""
    env = os.environ if env is None else env
    if any(env.get(name) for name in PROFILE_VARIABLES):
        return
    try:
        env[PROFILE_VARIABLES[0]] = graph_profile_file()
    except (ImportError, LookupError, ValueError):
        pass
