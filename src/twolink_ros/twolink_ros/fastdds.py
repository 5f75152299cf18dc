"""The graph's Fast DDS settings: the profile ``twolink_bringup/config/fastdds_graph.xml``
(what ROS QoS has no word for: a 50 ms writer heartbeat, a 3 s participant lease, reader
resource limits that honour the depth, and UDPv4 as the only transport; see the file's
comment for why not shared memory). Every twolink process points Fast DDS at it before
ROS starts, unless the user named their own.

Two variants are derived from that one file, each written once per content to the
temporary directory:

* loopback (:func:`loopback_profile_file`), for ``ROS_AUTOMATIC_DISCOVERY_RANGE=
  LOCALHOST``: UDP on 127.0.0.1 only, discovery by unicast to this host's participant
  ports. rmw_fastrtps implements LOCALHOST by adding a shared-memory transport of its own
  whatever the profile says (measured: shared-memory threads in a process with a
  UDP-only profile under LOCALHOST, none under SUBNET), so a twolink process asked for
  LOCALHOST runs with this variant and tells rmw SUBNET, which leaves the profile's
  transport alone; the processes it starts inherit both and keep them.
* composed (:func:`composed_profile_file`), for a process of several nodes: its
  participant ignores its own endpoints, and its nodes talk to each other in the process
  (:mod:`twolink_ros.intra_process`).

No rclpy here: the command line imports this before it knows whether it will start ROS
at all."""
from __future__ import annotations

import hashlib
import os
import tempfile

#: Fast DDS reads its XML profile from the first of these that is set (2.x, 3.x names)
PROFILE_VARIABLES = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')
RANGE_VARIABLE = 'ROS_AUTOMATIC_DISCOVERY_RANGE'
#: ROS's older switch for the same (rcl reads it when the range is not set)
LOCALHOST_ONLY_VARIABLE = 'ROS_LOCALHOST_ONLY'
PROFILE_NAME = 'fastdds_graph.xml'
#: the participant property that keeps DDS from matching a process's own endpoints
IGNORE_LOCAL = ('<propertiesPolicy><properties><property>'
                '<name>fastdds.ignore_local_endpoints</name><value>true</value>'
                '</property></properties></propertiesPolicy>')
#: the loopback variant's UDP transport: loopback only, and initial peers tried at this
#: many participant ids (Fast DDS default 4; a graph of isolated processes, its probe,
#: a recorder and restarted processes whose predecessors' ids are still taken use more)
LOOPBACK_TRANSPORT = ('<maxInitialPeersRange>32</maxInitialPeersRange>'
                      '<interfaceWhiteList><address>127.0.0.1</address></interfaceWhiteList>')
#: and its discovery: announcements to 127.0.0.1 only (a unicast metatraffic locator
#: keeps Fast DDS from adding its default multicast one, as rmw's LOCALHOST does)
LOOPBACK_DISCOVERY = ('<metatrafficUnicastLocatorList><locator><udpv4/></locator>'
                      '</metatrafficUnicastLocatorList><initialPeersList><locator><udpv4>'
                      '<address>127.0.0.1</address></udpv4></locator></initialPeersList>')
#: the spots of the graph profile the variants' text goes to
_PARTICIPANT_RTPS = '<rtps>'
_UDP_TYPE = '<type>UDPv4</type>'
_BUILTIN = '<builtin>'


def graph_profile_file() -> str:
    """The installed profile's path."""
    from ament_index_python.packages import get_package_share_directory
    return os.path.join(get_package_share_directory('twolink_bringup'), 'config',
                        PROFILE_NAME)


def _insert_after(text: str, spot: str, addition: str) -> str:
    at = text.index(spot) + len(spot)
    return f'{text[:at]}\n      {addition}{text[at:]}'


def _variant_file(kind: str, text: str) -> str:
    """``text`` written once per content to the temporary directory, named by its hash
    (the same file for every process), whole or absent with processes racing."""
    digest = hashlib.sha256(text.encode()).hexdigest()[:12]
    path = os.path.join(tempfile.gettempdir(), f'twolink_fastdds_{kind}_{digest}.xml')
    if not os.path.exists(path):
        part = f'{path}.{os.getpid()}'
        with open(part, 'w') as f:
            f.write(text)
        os.replace(part, path)
    return path


def _read(path: str | None) -> str:
    with open(path or graph_profile_file()) as f:
        return f.read()


def composed_profile_file(graph_file: str | None = None) -> str:
    """The profile ``graph_file`` (default: the installed one) with a participant that
    ignores its own endpoints (the property :data:`IGNORE_LOCAL`), for a process whose
    nodes hand their messages over in the process."""
    text = _read(graph_file)
    if IGNORE_LOCAL not in text:
        text = _insert_after(text, _PARTICIPANT_RTPS, IGNORE_LOCAL)
    return _variant_file('composed', text)


def loopback_profile_file(graph_file: str | None = None) -> str:
    """The profile ``graph_file`` (default: the installed one) confined to this host's
    loopback interface (:data:`LOOPBACK_TRANSPORT`, :data:`LOOPBACK_DISCOVERY`)."""
    text = _read(graph_file)
    if LOOPBACK_DISCOVERY not in text:
        text = _insert_after(_insert_after(text, _UDP_TYPE, LOOPBACK_TRANSPORT), _BUILTIN,
                             LOOPBACK_DISCOVERY)
    return _variant_file('loopback', text)


def our_profiles(graph_file: str | None = None) -> dict[str, tuple[bool, bool]]:
    """Every profile twolink uses, path -> (loopback, composed)."""
    base = graph_file or graph_profile_file()
    loopback = loopback_profile_file(base)
    return {base: (False, False), composed_profile_file(base): (False, True),
            loopback: (True, False), composed_profile_file(loopback): (True, True)}


def asks_for_localhost(env) -> bool:
    """Whether ``env`` asks ROS for discovery on this host only: the range LOCALHOST, or
    the older ``ROS_LOCALHOST_ONLY=1`` without a range."""
    asked = env.get(RANGE_VARIABLE)
    return asked == 'LOCALHOST' or (not asked and env.get(LOCALHOST_ONLY_VARIABLE) == '1')


def use_graph_profile(env=None, composed: bool = False,
                      localhost: bool | None = None) -> bool:
    """Point Fast DDS at twolink's profile in ``env`` (a dict; default ``os.environ``,
    before this process starts ROS) unless the user named a profile of their own:
    :func:`composed_profile_file`'s variant with ``composed``, and
    :func:`loopback_profile_file`'s where discovery is to stay on this host
    (``localhost``; None: as ``env`` asks, :func:`asks_for_localhost`, or as the twolink
    process that started this one decided), the range then SUBNET for rmw. Returns
    whether the process runs with one of twolink's profiles (False: the user's, whose
    range is left as it is, or Fast DDS's defaults without twolink_bringup installed, as
    in a core-only install)."""
    env = os.environ if env is None else env
    try:
        base = graph_profile_file()
    except (ImportError, LookupError, ValueError):
        return False
    ours = our_profiles(base)
    named = [env.get(name) for name in PROFILE_VARIABLES if env.get(name)]
    if named and (len(set(named)) > 1 or named[0] not in ours):
        return False
    if localhost is None:
        localhost = asks_for_localhost(env) or (bool(named) and ours[named[0]][0])
    wanted = {variant: path for path, variant in ours.items()}[(localhost, composed)]
    for name in PROFILE_VARIABLES[1:]:
        env.pop(name, None)
    env[PROFILE_VARIABLES[0]] = wanted
    if localhost:
        env[RANGE_VARIABLE] = 'SUBNET'
        env.pop(LOCALHOST_ONLY_VARIABLE, None)
    return True
