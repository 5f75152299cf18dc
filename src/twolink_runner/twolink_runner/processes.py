"""Start, watch and stop the twolink node graph as processes (no ros2 launch).

A node alone runs its own executable, found exactly as ``ros2 run`` finds it (the
package's ament index prefix plus ``lib/<package>/<executable>``); several nodes composed
in one process run in ``twolink_bringup``'s container. Every process gets the same
parameter file and namespace; DDS discovery stays on localhost unless the caller says
otherwise. Every process started here is stopped here, by its own pid (SIGINT, then
SIGTERM, then SIGKILL).
"""
from __future__ import annotations

from collections.abc import Callable
from collections.abc import Sequence
from dataclasses import dataclass
from dataclasses import field
import os
import signal
import subprocess
import sys
import time
from typing import IO

from twolink_core import interfaces
from twolink_core.graph.arrangement import parse_arrangement
from twolink_ros.fastdds import RANGE_VARIABLE
from twolink_ros.fastdds import use_graph_profile


def _die_with_parent() -> None:
    """In the child before exec: SIGTERM when the starting process dies (Linux
    PR_SET_PDEATHSIG), so no node outlives its runner, even one killed with SIGKILL."""
    try:
        import ctypes
        libc = ctypes.CDLL('libc.so.6', use_errno=True)
        libc.prctl(1, signal.SIGTERM, 0, 0, 0)          # PR_SET_PDEATHSIG = 1
    except OSError:
        pass


def executable_path(package: str, executable: str) -> str:
    """``<prefix>/lib/<package>/<executable>`` from the ament index, as ``ros2 run`` does."""
    from ament_index_python.packages import PackageNotFoundError
    from ament_index_python.packages import get_package_prefix
    try:
        prefix = get_package_prefix(package)
    except PackageNotFoundError:
        raise FileNotFoundError(f'package {package!r} not found in AMENT_PREFIX_PATH '
                                '(source ros2_ws/install/setup.bash)') from None
    path = os.path.join(prefix, 'lib', package, executable)
    if not os.access(path, os.X_OK):
        raise FileNotFoundError(f'no executable {executable!r} in {package!r} ({path})')
    return path


def default_params_file() -> str:
    """The installed ``twolink_bringup/config/twolink.yaml``."""
    from ament_index_python.packages import get_package_share_directory
    return os.path.join(get_package_share_directory('twolink_bringup'), 'config',
                        'twolink.yaml')


def set_discovery(env, localhost: bool = True, static_peers: str | None = None) -> None:
    """DDS settings in ``env`` (a dict or ``os.environ``): the graph's Fast DDS profile
    unless the user named one (:mod:`twolink_ros.fastdds`); discovery on localhost only
    (the default, unless the environment already chose: a range, or twolink's loopback
    profile from the process that started this one) or the subnet (``--network``: a
    LOCALHOST left by scripts/env.sh becomes SUBNET), plus static peers
    (``ROS_STATIC_PEERS``, ``;``-separated hosts) for networks without multicast."""
    if localhost:
        env.setdefault(RANGE_VARIABLE, 'LOCALHOST')
        use_graph_profile(env)
    else:
        if env.get(RANGE_VARIABLE, 'LOCALHOST') == 'LOCALHOST':
            env[RANGE_VARIABLE] = 'SUBNET'
        use_graph_profile(env, localhost=False)
    if static_peers:
        env['ROS_STATIC_PEERS'] = static_peers


def graph_env(domain_id: int | None = None, localhost: bool = True,
              static_peers: str | None = None) -> dict[str, str]:
    """Environment for the graph's processes."""
    env = os.environ.copy()
    if domain_id is not None:
        env['ROS_DOMAIN_ID'] = str(domain_id)
    set_discovery(env, localhost, static_peers)
    env.setdefault('PYTHONUNBUFFERED', '1')
    env.setdefault('RCUTILS_COLORIZED_OUTPUT', '0')
    return env


@dataclass
class NodeProcess:
    """One running process: a node's own executable, or the container with several."""

    package: str
    executable: str
    nodes: tuple[str, ...]
    popen: subprocess.Popen
    log_path: str | None = None
    extra: tuple = ()

    @property
    def name(self) -> str:
        """The process's label: its node, or its nodes joined by ``+``."""
        return '+'.join(self.nodes)

    @property
    def pid(self) -> int:
        return self.popen.pid

    def alive(self) -> bool:
        return self.popen.poll() is None

    def hosts(self, node: str) -> bool:
        """Whether node ``node`` runs in this process."""
        return node in self.nodes


@dataclass
class Graph:
    """The graph's nodes as processes sharing a parameter file and a namespace, spread
    over processes by an arrangement (:mod:`twolink_core.graph.arrangement`)."""

    params_file: str | None = None
    namespace: str = interfaces.DEFAULT_NAMESPACE
    overrides: Sequence[str] = ()
    domain_id: int | None = None
    localhost: bool = True
    log_dir: str | None = None
    nodes: list[NodeProcess] = field(default_factory=list)
    static_peers: str | None = None

    def command(self, nodes: Sequence[str],
                extra: Sequence[str] = ()) -> tuple[str, str, list[str]]:
        """(package, executable, argv) of a process running ``nodes``: a node alone runs
        its own executable, as ``ros2 run`` would start it; several run in the container."""
        if len(nodes) == 1:
            package, executable = interfaces.NODES[nodes[0]][:2]
            args = [executable_path(package, executable)]
        else:
            package, executable = interfaces.CONTAINER
            args = [executable_path(package, executable), '--nodes', ','.join(nodes)]
        args += ['--ros-args', '-r', f'__ns:={self.namespace}',
                 '--params-file', self.params_file or default_params_file()]
        for item in list(self.overrides) + list(extra):
            args += ['-p', item]
        return package, executable, args

    def start_process(self, nodes: Sequence[str], extra: Sequence[str] = ()) -> NodeProcess:
        """Start one process running ``nodes``, in its own session (so it can be signalled
        alone); its output goes to ``<log_dir>/<a+b>.log``."""
        nodes = tuple(nodes)
        package, executable, argv = self.command(nodes, extra)
        out: IO | int = subprocess.DEVNULL
        log_path = None
        if self.log_dir:
            os.makedirs(self.log_dir, exist_ok=True)
            log_path = os.path.join(self.log_dir, f'{"+".join(nodes)}.log')
            out = open(log_path, 'ab')
        popen = subprocess.Popen(argv, stdout=out, stderr=subprocess.STDOUT,
                                 stdin=subprocess.DEVNULL,
                                 env=graph_env(self.domain_id, self.localhost,
                                               self.static_peers),
                                 start_new_session=True, preexec_fn=_die_with_parent)
        if out is not subprocess.DEVNULL:
            out.close()
        proc = NodeProcess(package, executable, nodes, popen, log_path, tuple(extra))
        self.nodes.append(proc)
        return proc

    def restart(self, name: str) -> NodeProcess:
        """Start the process hosting node ``name`` again (after it died or was killed),
        with the same nodes and arguments; its log continues in the same file."""
        old = self.node(name)
        if old.alive():
            raise RuntimeError(f'{old.name} is still running (pid {old.pid})')
        return self.start_process(old.nodes, old.extra)

    def start(self, skip: Sequence[str] = (), arrangement: str = 'isolated') -> None:
        """Start the loop's nodes (:data:`interfaces.LOOP_NODES`) but those in ``skip``,
        spread over processes as ``arrangement`` says."""
        wanted = [n for n in interfaces.LOOP_NODES if n not in skip]
        for group in parse_arrangement(arrangement, wanted):
            self.start_process(group)

    def node(self, name: str) -> NodeProcess:
        """The most recently started process hosting node ``name``."""
        for proc in reversed(self.nodes):
            if proc.hosts(name):
                return proc
        raise KeyError(name)

    def latest(self) -> list[NodeProcess]:
        """The newest process of every group (older ones were restarted)."""
        latest = {p.name: p for p in self.nodes}
        return list(latest.values())

    def dead(self) -> list[NodeProcess]:
        """Processes that exited, newest process per group only."""
        return [p for p in self.latest() if not p.alive()]

    def kill(self, name: str, sig: int = signal.SIGKILL) -> None:
        """Send ``sig`` to the process hosting node ``name`` (every node in it) by its pid
        and reap it."""
        proc = self.node(name)
        if proc.alive():
            os.kill(proc.pid, sig)
        try:
            proc.popen.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.kill(proc.pid, signal.SIGKILL)
            proc.popen.wait(timeout=10)

    def stop(self, timeout_s: float = 8.0) -> dict[str, int]:
        """Stop every process started here: SIGINT, then SIGTERM, then SIGKILL."""
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            alive = [p for p in self.nodes if p.alive()]
            if not alive:
                break
            for p in alive:
                try:
                    os.kill(p.pid, sig)
                except ProcessLookupError:
                    pass
            deadline = time.monotonic() + (timeout_s if sig != signal.SIGKILL else 10.0)
            for p in alive:
                try:
                    p.popen.wait(timeout=max(0.0, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    pass
        return {f'{p.name}[{p.pid}]': p.popen.returncode for p in self.nodes}

    def __enter__(self) -> Graph:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


@dataclass
class ProcessEvent:
    """Something the supervisor saw: a process exited, or was started again."""

    kind: str                  #: 'exited' or 'respawned'
    process: NodeProcess
    text: str


class Supervisor:
    """Watches a graph's processes the way ``launch`` does: a process that exits is
    reported once and the others keep running (the bridge's watchdog then holds the
    motors at 0 V); with ``respawn`` it is started again ``respawn_delay_s`` after it
    exited (launch's ``respawn`` / ``respawn_delay``), its nodes afresh (a new controller
    starts from a clean state: bumpless), and not before ``predecessor_gone(process)``
    says the dead process has left the graph (:meth:`GraphSession.predecessor_gone
    <twolink_runner.session.GraphSession.predecessor_gone>` says why). ``poll`` is called
    from the runner's loop."""

    def __init__(self, graph: Graph, respawn: bool = False, respawn_delay_s: float = 1.0,
                 clock=time.monotonic,
                 predecessor_gone: Callable[[NodeProcess], bool] | None = None) -> None:
        self.graph = graph
        self.respawn = respawn
        self.respawn_delay_s = respawn_delay_s
        self._clock = clock
        self._gone = predecessor_gone or (lambda _proc: True)
        self._exited: dict[str, float] = {}         # group -> when it was seen dead
        self.deaths = 0
        self.respawns = 0

    def poll(self) -> list[ProcessEvent]:
        """Report new deaths; start again the dead groups whose delay has passed."""
        events = []
        now = self._clock()
        for proc in self.graph.dead():
            if proc.name not in self._exited:
                self._exited[proc.name] = now
                self.deaths += 1
                then = (f'; respawning in {self.respawn_delay_s:g} s' if self.respawn
                        else '; the other nodes keep running')
                events.append(ProcessEvent('exited', proc, f'{proc.name} (pid {proc.pid}) '
                                           f'exited with status {proc.popen.returncode}{then}'))
            elif self.respawn and now - self._exited[proc.name] >= self.respawn_delay_s \
                    and self._gone(proc):
                del self._exited[proc.name]
                new = self.graph.restart(proc.nodes[0])
                self.respawns += 1
                events.append(ProcessEvent('respawned', new, f'{new.name} respawned '
                                           f'(pid {new.pid})'))
        return events


def _full_topic(namespace: str, topic: str) -> str:
    ns = namespace.rstrip('/')
    return topic if topic.startswith('/') else f'{ns}/{topic}'


def _in_namespace(info, namespace: str) -> bool:
    return (info.node_namespace.rstrip('/') or '/') == (namespace.rstrip('/') or '/')


def present_loop_gids(probe, namespace: str) -> set[bytes]:
    """GIDs of every endpoint on the loop's topics that ``probe``'s graph shows now,
    whatever node (if any) it names."""
    gids = set()
    for topic in interfaces.LOOP_WIRING:
        full = _full_topic(namespace, topic)
        for infos in (probe.get_publishers_info_by_topic(full),
                      probe.get_subscriptions_info_by_topic(full)):
            gids |= {bytes(i.endpoint_gid) for i in infos}
    return gids


def loop_endpoint_gids(probe, namespace: str, nodes: Sequence[str]) -> set[bytes]:
    """GIDs of the loop endpoints (:data:`~twolink_core.interfaces.LOOP_WIRING`) of
    ``nodes`` that ``probe``'s graph shows now: taken before a killed process is started
    again, they tell its old endpoints, which stay in every participant's graph until the
    participant lease (3 s, the graph's Fast DDS profile) runs out, from the new process's."""
    gids = set()
    for topic, (writer, readers) in interfaces.LOOP_WIRING.items():
        full = _full_topic(namespace, topic)
        for infos, owners in ((probe.get_publishers_info_by_topic(full), (writer,)),
                              (probe.get_subscriptions_info_by_topic(full), readers)):
            gids |= {bytes(i.endpoint_gid) for i in infos
                     if i.node_name in nodes and i.node_name in owners
                     and _in_namespace(i, namespace)}
    return gids


def wait_for_graph(probe, namespace: str, nodes: Sequence[str], timeout_s: float,
                   topics: Sequence[str] | None = None, spin=None,
                   stale_gids: frozenset[bytes] | set[bytes] = frozenset()) -> None:
    """Spin ``probe`` until every node is up, every loop topic has both ends, and every
    end of the loop's wiring among ``nodes`` is in the graph by node name
    (:data:`~twolink_core.interfaces.LOOP_WIRING`: the recorder reading the reference
    does not stand for the controller reading it).

    ``spin(timeout_sec)`` processes the probe's callbacks (default: rclpy.spin_once).
    ``stale_gids``: endpoints of a killed process (:func:`loop_endpoint_gids`), which do
    not count as the ends of its restarted successor.
    """
    import rclpy

    from twolink_core.timing.pacing import missing_loop_ends
    if spin is None:
        def spin(timeout_sec):
            rclpy.spin_once(probe, timeout_sec=timeout_sec)
    topics = list(topics if topics is not None else interfaces.LOOP_TOPICS)
    ns = namespace.rstrip('/')

    def full(topic: str) -> str:
        return _full_topic(namespace, topic)

    def names(infos) -> set[str]:
        return {i.node_name for i in infos if _in_namespace(i, namespace)
                and bytes(i.endpoint_gid) not in stale_gids}
    deadline = time.monotonic() + timeout_s
    missing: list[str] = []
    while time.monotonic() < deadline:
        spin(0.05)
        present = {(n_ns.rstrip('/') or '/', n) for n, n_ns in
                   probe.get_node_names_and_namespaces()}
        missing = [n for n in nodes if (ns or '/', n) not in present]
        for topic in topics:
            if probe.count_publishers(full(topic)) < 1 or \
                    probe.count_subscribers(full(topic)) < 1:
                missing.append(full(topic))
        ends = {t: (names(probe.get_publishers_info_by_topic(full(t))),
                    names(probe.get_subscriptions_info_by_topic(full(t))))
                for t in interfaces.LOOP_WIRING}
        missing += missing_loop_ends(interfaces.LOOP_WIRING, nodes, ends)
        if not missing:
            return
    raise TimeoutError('graph not ready after {:g} s: missing {}'.format(
        timeout_s, ', '.join(missing)))


def eprint(*args) -> None:
    """Progress and diagnostics go to stderr."""
    print(*args, file=sys.stderr, flush=True)
