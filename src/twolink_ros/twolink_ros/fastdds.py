"""The graph's Fast DDS settings: the profile ``twolink_bringup/config/fastdds_graph.xml``
(what ROS QoS has no word for: a 50 ms writer heartbeat, a 3 s participant lease, reader
resource limits that honour the depth; see the file's comment). Every twolink process
points Fast DDS at it before ROS starts, unless the user named their own. The transports
are Fast DDS's defaults: shared memory between processes on one host, UDP otherwise.
(Until 2026-12-20 every process also set ``FASTDDS_BUILTIN_TRANSPORTS=UDPv4`` to keep
off shared memory; measured then, the Fast DDS 2.14 of these wheels ignores it: the same
threads, shared-memory receive threads among them, and the same 6 UDP datagrams in 3 s
of a 1 kHz JointState stream between two processes, set or not.) A process of several
nodes runs with the composed variant of the profile (:func:`composed_profile_file`), whose
participant ignores its own endpoints: its nodes talk to each other in the process
(:mod:`twolink_ros.intra_process`). No rclpy here: the command line imports this before
it knows whether it will start ROS at all."""
from __future__ import annotations

import hashlib
import os
import tempfile

#: Fast DDS reads its XML profile from the first of these that is set (2.x, 3.x names)
PROFILE_VARIABLES = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')
PROFILE_NAME = 'fastdds_graph.xml'
#: the participant property that keeps DDS from matching a process's own endpoints
IGNORE_LOCAL = ('<propertiesPolicy><properties><property>'
                '<name>fastdds.ignore_local_endpoints</name><value>true</value>'
                '</property></properties></propertiesPolicy>')
#: the spot of the graph profile the property goes to: the participant's ``<rtps>``
_PARTICIPANT_RTPS = '<rtps>'


def graph_profile_file() -> str:
    """The installed profile's path."""
    from ament_index_python.packages import get_package_share_directory
    return os.path.join(get_package_share_directory('twolink_bringup'), 'config',
                        PROFILE_NAME)


def composed_profile_file(graph_file: str | None = None) -> str:
    """The graph profile with a participant that ignores its own endpoints (the property
    :data:`IGNORE_LOCAL`), for a process whose nodes hand their messages over in the
    process. Derived from the one installed profile and written once per content to the
    temporary directory, named by its hash (the same file for every process)."""
    with open(graph_file or graph_profile_file()) as f:
        text = f.read()
    if IGNORE_LOCAL not in text:
        at = text.index(_PARTICIPANT_RTPS) + len(_PARTICIPANT_RTPS)
        text = f'{text[:at]}\n      {IGNORE_LOCAL}{text[at:]}'
    digest = hashlib.sha256(text.encode()).hexdigest()[:12]
    path = os.path.join(tempfile.gettempdir(), f'twolink_fastdds_composed_{digest}.xml')
    if not os.path.exists(path):
        part = f'{path}.{os.getpid()}'
        with open(part, 'w') as f:
            f.write(text)
        os.replace(part, path)           # whole or absent, with processes racing
    return path


def use_graph_profile(env=None, composed: bool = False) -> bool:
    """Point Fast DDS at :func:`graph_profile_file` in ``env`` (a dict; default
    ``os.environ``, before this process starts ROS) unless the user named a profile of
    their own; ``composed``: at :func:`composed_profile_file`. Returns whether the
    process runs with one of twolink's profiles (False: the user's, or Fast DDS's
    defaults without twolink_bringup installed, as in a core-only install)."""
    env = os.environ if env is None else env
    try:
        ours = graph_profile_file()
    except (ImportError, LookupError, ValueError):
        return False
    named = [env.get(name) for name in PROFILE_VARIABLES if env.get(name)]
    if named and named != [ours]:
        return False
    for name in PROFILE_VARIABLES[1:]:
        env.pop(name, None)
    env[PROFILE_VARIABLES[0]] = composed_profile_file(ours) if composed else ours
    return True
