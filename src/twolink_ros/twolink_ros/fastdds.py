"""The graph's Fast DDS settings: the profile ``twolink_bringup/config/fastdds_graph.xml``
(what ROS QoS has no word for: a 50 ms writer heartbeat, reader resource limits that
honour the depth; see the file's comment) and UDP without shared memory
(:data:`TRANSPORTS`). Every twolink process sets them before ROS starts, unless the user
chose their own. No rclpy here: the command line imports this before it knows whether it
will start ROS at all."""
from __future__ import annotations

import os

#: Fast DDS reads its XML profile from the first of these that is set (2.x, 3.x names)
PROFILE_VARIABLES = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')
PROFILE_NAME = 'fastdds_graph.xml'
#: Fast DDS's built-in transports: UDP only, no shared memory. After kill -9 of a process
#: on the same host, the shared-memory transport stalled the other processes' publish()
#: while it gave up on the dead reader's port (measured: up to 212 ms a call, 2 s gaps in
#: a lockstep loop, a bridge's 0 V 3.4 s late; with UDP never more than 5 ms)
TRANSPORTS_VARIABLE, TRANSPORTS = 'FASTDDS_BUILTIN_TRANSPORTS', 'UDPv4'


def graph_profile_file() -> str:
    """The installed profile's path."""
    from ament_index_python.packages import get_package_share_directory
    return os.path.join(get_package_share_directory('twolink_bringup'), 'config',
                        PROFILE_NAME)


def use_graph_profile(env=None) -> None:
    """Point Fast DDS at :func:`graph_profile_file` in ``env`` (a dict; default
    ``os.environ``, before this process starts ROS) unless a profile is named already,
    and give it UDP without shared memory (:data:`TRANSPORTS`) unless the user chose.
    Without twolink_bringup installed (a core-only install), Fast DDS keeps its
    defaults."""
    env = os.environ if env is None else env
    env.setdefault(TRANSPORTS_VARIABLE, TRANSPORTS)
    if any(env.get(name) for name in PROFILE_VARIABLES):
        return
    try:
        env[PROFILE_VARIABLES[0]] = graph_profile_file()
    except (ImportError, LookupError, ValueError):
        pass
