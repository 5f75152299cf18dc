"""A running graph plus an in-process probe node: what ``twolink up``, the experiments and
the topic-level tests all use.

The probe lives in its own rclpy context on the graph's domain. The plant is started with
``plant.autostart:=false`` and released through its ``~/start`` service only after every
node is up, every loop topic is matched, the probe's own subscriptions are matched and
every loop writer has matched every reader the probe knows of (each node's
``~/matched_subscriptions``), so nothing the caller wants to see is missed, from step 0
on. Every wait is on an event (a count, a reply, a message seen), bounded by a timeout
that names what did not happen.
"""
from __future__ import annotations

import atexit
from collections.abc import Callable
from collections.abc import Sequence
import os
import time
from typing import Any

import rclpy
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from twolink_core import interfaces
from twolink_core.graph.arrangement import default_arrangement
from twolink_core.graph.arrangement import parse_arrangement
from twolink_core.timing.pacing import unmatched_writers
from twolink_core.timing.rates import NS_PER_S
from twolink_core.timing.rates import LoopTiming
from twolink_core.wire.cdr import CdrError
from twolink_core.wire.cdr import header_stamp_ns
from twolink_ros import qos
from twolink_ros.messages import stamp_to_ns
from twolink_ros.process import WaitingMessageSweep
from twolink_ros.process import make_executor
from twolink_ros.rclpy_compat import RCLError
from twolink_ros.rclpy_compat import take_waiting_received
from twolink_runner import stacks
from twolink_runner.device import BOARDS
from twolink_runner.device import VirtualMcuProcess
from twolink_runner.processes import Graph
from twolink_runner.processes import loop_endpoint_gids
from twolink_runner.processes import present_loop_gids
from twolink_runner.processes import set_discovery
from twolink_runner.processes import wait_for_graph
from twolink_runner.recorded import PROBE_QOS
from twolink_runner.recorded import Recorded
from twolink_runner.recorder_watch import RecorderWatch
from twolink_runner.run_settings import device_loop_overrides
from twolink_runner.run_settings import loop_mode
from twolink_runner.run_settings import run_parameter

#: a service request (or its reply) sent before both ends matched is lost, not queued:
#: an idempotent request unanswered for this long is sent again
SERVICE_ATTEMPT_S = 1.0
#: longest turn of the probe while it waits for a condition: a recorded sample, taken
#: only between turns, reaches the condition at most this late
PROBE_TURN_S = 0.01


class GraphSession:
    """Start a graph (or attach to nodes started elsewhere) and watch it from a probe."""

    def __init__(self, params_file: str | None = None, overrides: Sequence[str] = (),
                 namespace: str = interfaces.DEFAULT_NAMESPACE,
                 domain_id: int | None = None, log_dir: str | None = None,
                 skip_nodes: Sequence[str] = (), autostart: bool = False,
                 localhost: bool = True, watch_clock: bool = False,
                 record_to: str | None = None, recorder_args: Sequence[str] = (),
                 arrangement: str | None = None, hardware: str | None = None,
                 mcu_args: Sequence[str] = (), local_nodes: Sequence[str] | None = None,
                 static_peers: str | None = None, controller: str = interfaces.CONTROLLER_NODE
                 ) -> None:
        # hardware: a device port (path or pyserial URL) replaces the plant node, in
        # realtime; 'sim'/'qemu' start a virtual MCU for it (mcu_args; ended by close()).
        # local_nodes: the loop nodes run here (None: all); the others are waited for
        # controller: the node in the controller's place (interfaces.BENCH_NODE: the
        # friction bench's open-loop PWM)
        self.mcu: VirtualMcuProcess | None = None
        overrides = [*overrides, *device_loop_overrides(params_file, overrides, hardware)]
        if hardware is not None:
            port = hardware
            if hardware in BOARDS:
                self.mcu = VirtualMcuProcess(params_file, overrides, log_dir, mcu_args,
                                             board=hardware)
                port = self.mcu.start()
            overrides = [*overrides, 'timing.mode:=realtime', 'driver.backend:=serial',
                         f'driver.port:={port}'] + ([] if autostart else
                                                    ['driver.autostart:=false'])
            skip_nodes = (*skip_nodes, interfaces.PLANT_NODE)
        self.hardware = hardware
        self.hardware_port = port if hardware is not None else None
        self.namespace = namespace
        self.mode = loop_mode(params_file, overrides)
        #: how the nodes are spread over processes (default: the mode's fastest)
        self.arrangement = arrangement or default_arrangement(self.mode,
                                                              hardware is not None)
        self.domain_id = domain_id if domain_id is not None else int(
            os.environ.get('ROS_DOMAIN_ID', '0'))
        # the runner's start handshake checks every writer's matches itself, so the
        # plant's own settle time (for autostart without a runner) is not needed
        extra = [] if autostart else ['plant.autostart:=false', 'plant.startup_settle_s:=0.0']
        self.stops_idle = hardware is None and float(run_parameter(
            params_file, overrides, 'plant.stop_after_s', 0.0)) > 0.0
        self.graph = Graph(params_file=params_file, namespace=namespace,
                           overrides=list(overrides) + extra, domain_id=self.domain_id,
                           log_dir=log_dir, localhost=localhost, static_peers=static_peers)
        self.skip_nodes = tuple(skip_nodes)
        self.controller = controller
        self.local_nodes = None if local_nodes is None else tuple(local_nodes)
        self.record_to = record_to
        self.autostart = autostart
        set_discovery(os.environ, localhost, static_peers)    # the probe's, before init
        self.context = Context()
        # rclpy's signal handlers would act at any point inside rclpy; the runner decides
        # what a signal means instead (request_stop) and stops at a safe point
        rclpy.init(context=self.context, domain_id=self.domain_id,
                   signal_handler_options=SignalHandlerOptions.NO)
        self.stop_requested = False
        self.probe: Node = rclpy.create_node('twolink_probe', context=self.context)
        # the nodes' executor (the EventsExecutor: a probe standing in for a lockstep node,
        # e.g. the identification program, answers each sample without rebuilding a wait
        # set: the friction bench took 14 s instead of 18 s, 21.5 CPU-s instead of 31),
        # with the nodes' safety net under it (WaitingMessageSweep)
        self.executor = make_executor(context=self.context)
        self.executor.add_node(self.probe)
        self._sweep = WaitingMessageSweep([self.probe])
        # the readers of the 1 kHz streams the probe records or watches live on a node no
        # executor spins: a sample waits in its reader's history (deep enough for a
        # whole run) until the next turn takes every waiting one in a row, instead of
        # waking the executor once per sample (a turn rebuilds its wait set: ~0.1 ms;
        # measured, watching joint_states that way cost the probe 6 CPU-s and the
        # graph 40 % of its pace in a 10 s lockstep run)
        self.reader: Node = rclpy.create_node('twolink_probe_reader', context=self.context)
        #: (reader, handler(raw, received monotonic ns)) of every stream taken in turns
        self._taken: list[tuple[Any, Callable[[bytes, int], None]]] = []
        self.recorded: dict[str, Recorded] = {}
        self.sim_time_ns = -1
        # the time: only the newest matters here, so one deep (a probe that fell behind
        # takes one message, not the backlog). The graph's own time (/clock is the
        # domain's): the plant's plant/progress, every 20 steps; a device has no plant,
        # and then the joint_states the driver bridge publishes for it
        if watch_clock and hardware is None:
            self.take_in_turns(ClockMsg, interfaces.PLANT_PROGRESS,
                               lambda raw, _ns: self._on_clock(raw), qos.LATEST)
        elif watch_clock:
            self.take_in_turns(JointState, interfaces.JOINT_STATES,
                               lambda raw, _ns: self._on_clock(raw), qos.LATEST)
        self.idle_at_ns: int | None = None              # plant/idle, once seen
        self.probe.create_subscription(ClockMsg, self.topic(interfaces.PLANT_IDLE),
                                       self._on_idle, qos.LATCHED)
        self.plant_period_ns = round(NS_PER_S / float(run_parameter(
            params_file, overrides, 'timing.plant_rate_hz', LoopTiming().plant_rate_hz)))
        #: the run's recorder as the probe sees it (None: no recorder)
        self.recorder = RecorderWatch(
            self.probe, self.topic, self.spin_until, record_to, recorder_args,
            self.plant_period_ns, lambda: any(p.hosts(interfaces.RECORDER_NODE)
                                              for p in self.graph.dead())) \
            if record_to else None
        self._clients: dict[str, Any] = {}
        self._closed = False
        atexit.register(self.close)          # never leave processes behind

    # -- topics -----------------------------------------------------------------------
    def topic(self, relative: str) -> str:
        """Fully qualified name of a graph topic."""
        if relative.startswith('/'):
            return relative
        return f'{self.namespace.rstrip("/")}/{relative}'

    def record(self, relative: str, msg_type: Any) -> Recorded:
        """Collect every message of a topic from now on (raw, deserialized on demand),
        taken at every turn of the probe (:meth:`spin_until`, :meth:`spin`), with the
        monotonic time each one was received."""
        rec = Recorded(self.topic(relative), msg_type)

        def keep(raw: bytes, received_ns: int) -> None:
            rec.raw.append(raw)
            rec.received_ns.append(received_ns)
        rec.subscription = self.take_in_turns(msg_type, relative, keep, PROBE_QOS)
        self.recorded[relative] = rec
        return rec

    def take_in_turns(self, msg_type: Any, relative: str,
                      handler: Callable[[bytes, int], None], qos_profile) -> Any:
        """A reader of a topic on the probe's unspun node: at every turn of the probe
        (at most :data:`PROBE_TURN_S` apart while it waits) ``handler(raw, received_ns)``
        gets each sample that came since, oldest first, with the monotonic time the
        middleware received it. For 1 kHz streams: no executor wake-up per sample."""
        sub = self.reader.create_subscription(msg_type, self.topic(relative),
                                              lambda _msg: None, qos_profile, raw=True)
        self._taken.append((sub, handler))
        return sub

    def publisher(self, relative: str, msg_type: Any, qos_profile=qos.LOOP):
        """A probe publisher on a graph topic (for injecting messages)."""
        return self.probe.create_publisher(msg_type, self.topic(relative), qos_profile)

    def _on_clock(self, msg: bytes) -> None:
        try:
            self.sim_time_ns = header_stamp_ns(msg)
        except CdrError:
            pass                          # not the plant's (a fuzzing test's): ignored

    def _on_idle(self, msg: ClockMsg) -> None:
        self.idle_at_ns = stamp_to_ns(msg.clock)

    # -- services ---------------------------------------------------------------------
    def client(self, srv_type: Any, relative: str, timeout_s: float = 30.0):
        """The probe's client of a graph service, made once and kept, ready (its request
        writer and reply reader matched, as the client sees it)."""
        name = self.topic(relative)
        if name not in self._clients:
            client = self.probe.create_client(srv_type, name)
            self.spin_until(client.service_is_ready, timeout_s, f'the service {name}')
            self._clients[name] = client
        return self._clients[name]

    def call(self, srv_type: Any, relative: str, request: Any, timeout_s: float = 30.0,
             idempotent: bool = True) -> Any:
        """Call a graph service and return its reply. A request or reply that DDS drops
        because the server's reply writer has not matched this client yet never comes:
        an idempotent request is sent again after :data:`SERVICE_ATTEMPT_S` without a
        reply, until ``timeout_s``; another is sent once."""
        deadline = time.monotonic() + timeout_s
        client = self.client(srv_type, relative, timeout_s)
        while True:
            future = client.call_async(request)
            left = deadline - time.monotonic()
            try:
                self.spin_until(future.done, max(0.05, min(SERVICE_ATTEMPT_S, left)
                                                 if idempotent else left),
                                f'the reply of {self.topic(relative)}')
                return future.result()
            except TimeoutError:
                client.remove_pending_request(future)
                if not idempotent or time.monotonic() >= deadline:
                    stacks = self.stacks_of(relative.split('/')[0], native=True)
                    raise TimeoutError(f'timed out after {timeout_s:g} s waiting for the '
                                       f'reply of {self.topic(relative)}'
                                       + (f'; its process\'s threads:\n{stacks}'
                                          if stacks else '')) from None

    def stacks_of(self, name: str, timeout_s: float = 3.0, native: bool = False) -> str:
        """Every thread's Python stack in the process here hosting node ``name``
        (:data:`~twolink_ros.process.STACK_DUMP_SIGNAL`, written to its log) and, with
        ``native`` and gdb installed, their native stacks (:mod:`twolink_runner.stacks`;
        gdb stops the process for a second or two: a lockstep run then trips its
        timeout); '' when no live process here hosts it or nothing came."""
        from twolink_ros.process import STACK_DUMP_SIGNAL
        try:
            proc = self.graph.node(name)
        except KeyError:
            return ''
        if not proc.alive() or proc.log_path is None:
            return ''
        python = stacks.python_stacks(proc.pid, proc.log_path, timeout_s, STACK_DUMP_SIGNAL)
        frames = stacks.native_stacks(proc.pid) if native else ''
        return python + (f'native stacks (gdb):\n{frames}\n' if frames else '')

    # -- life cycle -------------------------------------------------------------------
    def request_stop(self, *_args) -> None:
        """Signal-handler safe: ask the running loop to stop (KeyboardInterrupt at the next
        turn)."""
        self.stop_requested = True

    def _spin_once(self, timeout_sec: float) -> None:
        """One executor turn; a requested stop, or a context shut down from outside,
        becomes KeyboardInterrupt here, at a safe point."""
        if self.stop_requested or not self.context.ok():
            raise KeyboardInterrupt
        try:
            self.executor.spin_once(timeout_sec=timeout_sec)
            self.take_now()
        except (ExternalShutdownException, RCLError):
            if self.context.ok():
                raise
            raise KeyboardInterrupt from None

    def take_now(self) -> None:
        """Take every message waiting in the readers of :meth:`take_in_turns` now (the
        recorded topics, the clock). A callback per sample cost
        a turn of the executor each (~0.1 ms with the SingleThreadedExecutor here): at
        1 kHz a topic that took a share of a core a loaded machine did not always give
        the probe, which then fell behind until the writers' history overflowed (seen:
        10,000 of 52,000 samples). Taking them in a row is ten times cheaper; a reader
        hands out its messages oldest first, whoever takes them. Reception times are the
        middleware's (system clock), on the monotonic clock."""
        to_monotonic_ns = time.monotonic_ns() - time.time_ns()
        for sub, handler in self._taken:
            for data, received_ns in take_waiting_received(sub):
                handler(data, received_ns + to_monotonic_ns)

    def spin(self, seconds: float) -> None:
        """Process probe callbacks for a wall-clock time."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self._spin_once(min(PROBE_TURN_S, max(0.0, end - time.monotonic())))

    def spin_until(self, predicate: Callable[[], bool], timeout_s: float,
                   what: str = 'condition', allow_dead: bool = False) -> None:
        """Spin until ``predicate()`` is true; TimeoutError naming ``what`` otherwise.
        A node that exits meanwhile is an error unless ``allow_dead`` (a test killed it)."""
        end = time.monotonic() + timeout_s
        next_dead_check = 0.0
        while not predicate():
            now = time.monotonic()
            if now > end:
                raise TimeoutError(f'timed out after {timeout_s:g} s waiting for {what}')
            # polling every process after each of thousands of 1 kHz callbacks slowed the
            # probe until it lost most samples under load: every 50 ms is soon enough
            if not allow_dead and now >= next_dead_check:
                next_dead_check = now + 0.05
                dead = self.graph.dead()
                if dead:
                    raise RuntimeError('node(s) exited: ' + ', '.join(
                        f'{p.name} (status {p.popen.returncode})' for p in dead))
            self._spin_once(PROBE_TURN_S)

    def processes(self) -> tuple[tuple[str, ...], ...]:
        """The process groups this session starts (recorder first: it must see every
        message), as the arrangement spreads them."""
        nodes = ([interfaces.RECORDER_NODE] if self.record_to else []) + \
            [n for n in self.loop_nodes() if self.runs_here(n)]
        return parse_arrangement(self.arrangement, nodes)

    def loop_nodes(self) -> list[str]:
        """The loop's nodes in the whole graph (on every host), start order."""
        return [self.controller if n == interfaces.CONTROLLER_NODE else n
                for n in interfaces.LOOP_NODES if n not in self.skip_nodes]

    def runs_here(self, node: str) -> bool:
        """Whether this session starts ``node`` (not skipped, not another host's)."""
        return node not in self.skip_nodes and (self.local_nodes is None
                                                or node in self.local_nodes)

    def remote_nodes(self) -> list[str]:
        """Loop nodes that other hosts run."""
        return [n for n in self.loop_nodes() if not self.runs_here(n)]

    def start(self, timeout_s: float = 60.0, start_simulation: bool = True) -> None:
        """Start the nodes, wait until all is matched, then release the plant."""
        for group in self.processes():
            extra = self.recorder.overrides() if interfaces.RECORDER_NODE in group else []
            self.graph.start_process(group, extra)
        if self.recorder is not None:
            replaced = () if self.controller == interfaces.CONTROLLER_NODE else \
                (interfaces.CONTROLLER_NODE,)
            self.recorder.wait_subscribed((*self.skip_nodes, *replaced), timeout_s)
        if not self.skip_nodes or self.remote_nodes():
            wait_for_graph(self.probe, self.namespace, self.loop_nodes(), timeout_s,
                           spin=self._spin_once)
        self.wait_for_probe_matches(timeout_s)
        self.wait_for_writer_matches(timeout_s)
        timekeeper = interfaces.BRIDGE_NODE if self.hardware is not None else \
            interfaces.PLANT_NODE
        if start_simulation and not self.autostart and self.runs_here(timekeeper):
            self.start_simulation(timeout_s)

    def wait_for_probe_matches(self, timeout_s: float) -> None:
        """Until every probe subscription is matched with a publisher at the DDS level
        (the graph cache can know a publisher before the reader has matched it)."""
        for rec in self.recorded.values():
            self.spin_until(lambda rec=rec: rec.subscription.get_publisher_count() > 0,
                            timeout_s, f'a matched publisher on {rec.topic}')

    def wait_for_writer_matches(self, timeout_s: float) -> None:
        """Until every loop node's writers have matched every reader the probe knows of on
        their topics (the probe's own and the recorder's among them), and its readers
        every writer: each side of a pair matches on its own discovery message, and
        samples sent before both have are lost (seen: the first 2 of a run)."""
        import json
        deadline = time.monotonic() + timeout_s
        short = ['no answer yet']
        while True:
            reported = {}
            for node in self.loop_nodes():
                left = max(0.1, deadline - time.monotonic())
                reply = self.call(Trigger, f'{node}/matched_subscriptions', Trigger.Request(),
                                  left)
                reported[node] = json.loads(reply.message)
            written = {t for ends in reported.values() for t in ends['writers']}
            read = {t for ends in reported.values() for t in ends['readers']}
            short = unmatched_writers(reported,
                                      {t: self.probe.count_subscribers(t) for t in written},
                                      {t: self.probe.count_publishers(t) for t in read})
            if not short:
                return
            if time.monotonic() >= deadline:
                raise TimeoutError(f'timed out after {timeout_s:g} s waiting for writers and '
                                   f'readers to match: {", ".join(short)}')
            self._spin_once(0.01)

    def loop_endpoints_of(self, name: str) -> set[bytes]:
        """The loop endpoints (GIDs) of the process hosting node ``name``, as the probe sees
        them now: take them before that process is started again (:meth:`restart`)."""
        return loop_endpoint_gids(self.probe, self.namespace, self.graph.node(name).nodes)

    def wait_for_restarted(self, stale_gids: set[bytes], timeout_s: float = 60.0) -> None:
        """Until a restarted process's loop endpoints are in the graph (its old ones,
        ``stale_gids``, which stay there for the participant lease, do not count) and every
        writer and reader of the loop has matched the other side: a plant released before
        its readers have matched its writer loses its first steps to them (seen: a
        restarted run answered with 0 V for two steps, no longer the offline run)."""
        wait_for_graph(self.probe, self.namespace, self.loop_nodes(), timeout_s,
                       spin=self._spin_once, stale_gids=stale_gids)
        self.wait_for_writer_matches(timeout_s)

    def predecessor_gone(self, stale_gids: set[bytes]) -> bool:
        """Whether a dead process's loop endpoints (``stale_gids``, taken when it died) have
        left the probe's graph: its participant's lease has run out.

        A process started before then takes the dead one's participant id, so its ports,
        while every other participant still holds the dead participant at those ports;
        measured, a controller killed with kill -9 and started again at once, in one
        isolated lockstep graph beside a busy core: 4 of 95 restarts never worked (the new
        controller constructed, then no sample and no service reply; or its node name, or
        the bridge's, gone from the probe's graph), at a 3 s and at a 10 s lease; started
        once its predecessor had left the graph, 1 of 124 (README: the cause left open)."""
        return not (stale_gids & present_loop_gids(self.probe, self.namespace))

    def restart(self, name: str, timeout_s: float = 60.0):
        """Start the process hosting node ``name`` again (after it died or was killed),
        once the dead one has left the graph (:meth:`predecessor_gone`: up to the 3 s
        lease), and wait until the graph has matched it (:meth:`wait_for_restarted`); a
        restarted plant then waits for :meth:`start_simulation`."""
        stale = self.loop_endpoints_of(name)
        self.spin_until(lambda: self.predecessor_gone(stale), timeout_s,
                        f'the dead process of {name} to leave the graph', allow_dead=True)
        proc = self.graph.restart(name)
        self.wait_for_restarted(stale, timeout_s)
        return proc

    def start_simulation(self, timeout_s: float = 30.0) -> None:
        """Call the plant's ``~/start`` service (the serial bridge's, against a device),
        again if a request goes unanswered (a request sent before the server matched, or
        to a plant that died and was restarted, is lost: services do not queue for late
        joiners)."""
        node = interfaces.BRIDGE_NODE if self.hardware is not None else interfaces.PLANT_NODE
        name = f'{node}/start'
        # a plant restarted since the last call has a new server: a new client for it
        old = self._clients.pop(self.topic(name), None)
        if old is not None:
            self.probe.destroy_client(old)
        # sent again while unanswered: a second request to a started plant is answered
        # 'already running' and changes nothing
        self.call(Trigger, name, Trigger.Request(), timeout_s)

    def now_ns(self, clock_topic: str | None = None) -> int:
        """Simulated time seen by the probe: a recorded stamped topic's, else the newest
        plant/progress (or a device's joint_states) stamp (``watch_clock``)."""
        if clock_topic is not None:
            return self.recorded[clock_topic].last_stamp_ns()
        return self.sim_time_ns

    def run_until_sim_time(self, seconds: float, timeout_s: float,
                           progress: Callable[[float], None] | None = None,
                           clock_topic: str | None = interfaces.JOINT_STATES,
                           allow_dead: bool = False, idle_ends: bool = False) -> None:
        """Spin until simulated time reaches ``seconds``.

        Time is read from a recorded stamped topic (default joint_states, which must be
        recorded) or, with ``clock_topic=None``, from the newest plant/progress stamp the
        probe saw (``watch_clock=True``; a device's joint_states).
        ``idle_ends``: the plant's plant/idle (its stop time, ``seconds``) ends the wait
        too, for a clock that reports less often than every step (recorder/progress).
        """
        target = int(round(seconds * 1e9))
        last_report = 0.0

        def reached() -> bool:
            nonlocal last_report
            now = self.now_ns(clock_topic)
            if idle_ends and self.idle_at_ns is not None:
                now = max(now, self.idle_at_ns)
            if progress is not None and time.monotonic() - last_report > 1.0:
                last_report = time.monotonic()
                progress(max(now, 0) / 1e9)
            return now >= target
        self.spin_until(reached, timeout_s, f'simulated time {seconds:g} s', allow_dead)

    def settle_last_step(self, timeout_s: float = 30.0) -> None:
        """Before :meth:`close`: with ``plant.stop_after_s`` (simulated plant), until the
        plant says on ``plant/idle`` that its last step is out and answered, then (with a
        recorder of joint_states) until the recorder reports it has written that far; the
        nodes' exits then wait for every reliable message to be acknowledged (the
        recorder's among them), and the recorder takes what waits in its readers before
        it closes.
        Without a stop time the loop runs until it is stopped: nothing to wait for. A
        node that died meanwhile does not end the wait (the bridge's watchdog answers for
        a dead controller); a dead plant, which will not go idle, does."""
        if not (self.stops_idle and interfaces.PLANT_NODE in self.loop_nodes()):
            return

        def plant_dead() -> bool:
            return self.runs_here(interfaces.PLANT_NODE) and any(
                p.hosts(interfaces.PLANT_NODE) for p in self.graph.dead())
        self.spin_until(lambda: self.idle_at_ns is not None or plant_dead(), timeout_s,
                        'the plant to go idle at plant.stop_after_s (plant/idle)',
                        allow_dead=True)
        if self.idle_at_ns is not None and self.recorder is not None and \
                self.recorder.records_states():
            self.recorder.wait_caught_up(self.idle_at_ns, timeout_s)

    def close(self) -> dict[str, int]:
        """Stop every process (the recorder last, so it has every message), then the
        probe."""
        if self._closed:
            return {f'{p.name}[{p.pid}]': p.popen.returncode for p in self.graph.nodes}
        self._closed = True
        atexit.unregister(self.close)
        recorders = [p for p in self.graph.nodes if p.nodes == (interfaces.RECORDER_NODE,)]
        others = [p for p in self.graph.nodes if p not in recorders]
        self.graph.nodes = others
        codes = self.graph.stop()
        if recorders:
            # every loop node waited, before it exited, for the recorder to acknowledge
            # its messages; the recorder takes what waits in its readers before closing
            self.graph.nodes = recorders
            codes.update(self.graph.stop(timeout_s=30.0))
            self.graph.nodes = others + recorders
        if self.mcu is not None:
            codes[f'{self.mcu.name}[{self.mcu.pid}]'] = self.mcu.stop()
        # every node waited for its reliable readers' acknowledgements before it exited:
        # what it sent is in the probe's readers now; take it (no spin for a guessed time)
        self.take_now()
        try:
            self.executor.shutdown(timeout_sec=1.0)
            self.reader.destroy_node()
            self.probe.destroy_node()
        finally:
            rclpy.try_shutdown(context=self.context)
        return codes

    def __enter__(self) -> GraphSession:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
