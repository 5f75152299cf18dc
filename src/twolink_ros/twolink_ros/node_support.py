"""What every twolink node shares: the canonical main (one node or several in one
process), the executor, start-up errors, throttled warnings, publisher counting and
input-stall watching."""
from __future__ import annotations

from collections.abc import Callable
from collections.abc import Sequence
import os
import re
import signal
import sys
import threading
import time

import rclpy
from rclpy.clock import Clock
from rclpy.clock import ClockType
from rclpy.exceptions import InvalidParameterTypeException
from rclpy.exceptions import InvalidParameterValueException
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future

from twolink_core.errors import ParameterError
from twolink_core.errors import StartupError
from twolink_core.health import WARN
from twolink_core.health import ProblemLog
from twolink_core.health import RateMeter
from twolink_core.streams import StampGate
from twolink_ros.fastdds import use_graph_profile
from twolink_ros.messages import MessageError
from twolink_ros.rclpy_compat import RCLError
from twolink_ros.rclpy_compat import raised_in_take
from twolink_ros.rclpy_compat import take_waiting

EXIT_BAD_PARAMETER = 2


class Throttled:
    """Warn at most once per ``period_s`` per key (so each distinct problem is shown);
    every report also goes to :attr:`log`, which the node's ``/diagnostics`` read."""

    def __init__(self, node: Node, period_s: float = 2.0) -> None:
        self._node = node
        self._period = period_s
        self._last: dict[str, float] = {}
        self.counts: dict[str, int] = {}
        self.log = ProblemLog()

    def warn(self, key: str, text: str, level: int = WARN) -> None:
        """Log ``text`` unless ``key`` was logged within the period; count every call.
        ``level``: what ``/diagnostics`` make of it (WARN, or ERROR for a safety stop)."""
        self.counts[key] = self.counts.get(key, 0) + 1
        now = time.monotonic()
        self.log.record(key, text, level, now)
        if now - self._last.get(key, -1e9) >= self._period:
            self._last[key] = now
            suppressed = self.counts[key] - 1
            extra = f' ({suppressed} more since last report)' if suppressed > 0 else ''
            self._node.get_logger().warning(text + extra)
            self.counts[key] = 0

    def rearm(self, key: str) -> None:
        """Log the next ``key`` at once (a new episode of a problem that had ended)."""
        self._last.pop(key, None)

    def reject(self, topic: str, err: Exception) -> None:
        """Report a rejected message; throttled per topic and per kind of fault (the text
        with its numbers masked), so each distinct problem is reported."""
        kind = re.sub(r'[-+]?(\d+\.?\d*(e[-+]?\d+)?|nan|inf)', '#', str(err))
        self.warn(f'{topic}|{kind}', f'rejected {topic}: {err}')


#: Executors a process can spin its nodes with (``TWOLINK_EXECUTOR`` picks one).
EXECUTORS = ('events', 'single')
DEFAULT_EXECUTOR = 'events'
#: Longest wait of one executor turn: the EventsExecutor must never wait unbounded (with no
#: timeout its spin_once pins a core in C++ and ignores signals).
SPIN_TIMEOUT_S = 0.1


def make_executor(kind: str | None = None, context=None):
    """The executor of a node process.

    ``events`` (default): rclpy's EventsExecutor, which dispatches from C++ as events
    arrive instead of rebuilding a wait set in Python for every callback (8 x the lockstep
    rate of SingleThreadedExecutor with the loop in one process, measured).
    ``single``: rclpy's SingleThreadedExecutor, for comparison (benchmarks).
    """
    kind = kind or os.environ.get('TWOLINK_EXECUTOR', DEFAULT_EXECUTOR)
    if kind not in EXECUTORS:
        raise ParameterError('TWOLINK_EXECUTOR', kind, 'must be one of ' + ', '.join(EXECUTORS))
    if kind == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor(context=context)
    return SingleThreadedExecutor(context=context)


class WaitingMessageSweep:
    """A safety net under the EventsExecutor: every ``period_s`` it takes the messages
    still waiting in any subscription of the process's nodes and runs their callbacks.

    The EventsExecutor takes as many messages as the middleware reported events; should
    rmw_fastrtps ever report fewer (seen with a recorder in another process under load),
    a message would wait for the next one on its topic, which in lockstep never comes.
    A sweep that finds one counts it (``found``); order per topic is kept (a reader hands
    its messages out oldest first whoever takes them)."""

    def __init__(self, nodes: Sequence[Node], period_s: float = 0.05) -> None:
        self.nodes = list(nodes)
        self.found = 0
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.timer = self.nodes[0].create_timer(period_s, self.sweep, clock=steady)

    def sweep(self) -> None:
        """Take and handle every waiting message now."""
        for node in self.nodes:
            for sub in list(node.subscriptions):
                for msg in take_waiting(sub):
                    self.found += 1
                    sub.callback(msg)


class StopSignals:
    """SIGINT and SIGTERM as a request to stop, with the context left up.

    rclpy's own handler shuts the context down at the signal, before the nodes are
    destroyed: a publisher then cannot wait for its readers' acknowledgements (rcl
    refuses, "publisher's context is invalid"), so the last messages a recorder had not
    yet acknowledged were lost at every stop. With rclpy's handler off
    (``SignalHandlerOptions.NO``), these handlers only set :attr:`requested`; the spin
    loop ends, each node flushes and is destroyed, then the context is shut down. A second
    signal while stopping calls ``on_second`` (default: exit at once, status 130), as a
    second Ctrl-C does in ``ros2 run``."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self, on_second: Callable[[int], None] | None = None) -> None:
        self.requested: str | None = None          #: the first signal's name, once seen
        self._on_second = on_second or (lambda _sig: os._exit(130))
        self._previous = {}
        #: called once at the first signal (the spin loop completes the future its
        #: executor turn waits on: a turn busy with a lockstep loop does not end otherwise)
        self.on_request: Callable[[], None] | None = None

    def install(self) -> StopSignals:
        """Handle the signals from now on (main thread only)."""
        for sig in self.SIGNALS:
            self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def restore(self) -> None:
        """Give the signals back to the handlers they had before :meth:`install`."""
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous.clear()

    def _handle(self, sig: int, _frame) -> None:
        if self.requested is not None:
            self._on_second(sig)
            return
        self.requested = signal.Signals(sig).name
        if self.on_request is not None:
            self.on_request()

    def __bool__(self) -> bool:
        return self.requested is not None


def spin_nodes(executor, nodes, context, stop: StopSignals | None = None) -> None:
    """Spin until ``stop`` is requested or the context shuts down, in bounded turns (a
    signal is seen within one turn): the EventsExecutor runs its C++
    event loop for :data:`SPIN_TIMEOUT_S` per turn (waiting on a future that never
    completes: this rclpy's ``spin()`` takes no timeout, and one Python turn per callback
    would cost a fifth of the loop). A message rclpy itself fails
    to take is dropped with a throttled error; an error raised in a callback ends the
    process (in every arrangement: composed or alone, a node that raises, raises)."""
    warn = Throttled(nodes[0])
    events = not isinstance(executor, SingleThreadedExecutor)
    never = Future()                  # bounds the EventsExecutor's run to a timeout
    if stop is not None:
        # the EventsExecutor's turn does not end at its timeout while events keep coming
        # (a lockstep loop in one process): a signal completes the future it waits on
        stop.on_request = lambda: never.done() or never.set_result(None)
    while context.ok() and not stop:
        try:
            if events:
                executor.spin_until_future_complete(never, timeout_sec=SPIN_TIMEOUT_S)
            else:
                executor.spin_once(timeout_sec=SPIN_TIMEOUT_S)
        except RuntimeError as err:
            if not context.ok():
                return                                 # shutting down anyway
            if not raised_in_take(err, 'spin_nodes'):
                raise                                  # a bug in a callback: fail loudly
            warn.warn('take', f'dropped an incoming message rclpy could not take: {err}')


#: after its nodes are destroyed a process has this long to finish shutting down the
#: middleware before it exits anyway (seen once in a loaded suite: a node hung past its
#: final flush until the runner's SIGKILL)
EXIT_STALL_S = 5.0


def _exit_stalled(status: int) -> None:
    sys.stderr.write(f'[WARN] middleware shutdown stalled for {EXIT_STALL_S:g} s after '
                     f'every node was destroyed: exiting with status {status}\n')
    sys.stderr.flush()
    os._exit(status)


def run_nodes(factories: Sequence[Callable[[], Node]], args: list[str] | None = None) -> int:
    """demo_nodes_py's main for one or several nodes in one process under one executor:
    init, build every node, spin, and a clean exit with status 0 on Ctrl-C/SIGTERM. A bad
    parameter stops the process with one line naming it and exit status 2. It does not
    return: once its nodes are destroyed (their last messages flushed, a bag closed) the
    process ends with that status without the interpreter's teardown, and a middleware
    shutdown that stalls is cut short after :data:`EXIT_STALL_S` (plus a second a node).
    An exception from a callback still propagates (a traceback, status 1)."""
    # a signal only ends the spin loop (StopSignals): the context stays up until every
    # node has flushed its last messages and been destroyed
    stop = StopSignals().install()
    use_graph_profile()                 # `ros2 run` too, not only under a runner
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    context = rclpy.get_default_context()
    nodes: list[Node] = []
    status = 0
    try:
        for factory in factories:
            nodes.append(factory())
        executor = make_executor(context=context)
        for node in nodes:
            executor.add_node(node)
        WaitingMessageSweep(nodes)
        spin_nodes(executor, nodes, context, stop)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RCLError:
        # SIGINT/SIGTERM shut the context down while the executor was waiting; rclpy of
        # this version reports that as an RCLError rather than ExternalShutdownException.
        if context.ok():
            raise
    except (ParameterError, InvalidParameterValueException, InvalidParameterTypeException,
            ParameterException) as err:
        sys.stderr.write(f'[FATAL] invalid parameter: {err}\n')
        sys.stderr.flush()
        status = EXIT_BAD_PARAMETER
    except StartupError as err:
        sys.stderr.write(f'[FATAL] {err}\n')
        sys.stderr.flush()
        status = EXIT_BAD_PARAMETER
    finally:
        # the nodes' own flush (report_published: up to 1 s each) comes on top
        failing = sys.exc_info()[0] is not None          # a bug propagating: status 1
        guard = threading.Timer(EXIT_STALL_S + len(nodes), _exit_stalled,
                                (1 if failing else status,))
        guard.daemon = True
        guard.start()
        for node in reversed(nodes):
            node.destroy_node()
        rclpy.try_shutdown()
        guard.cancel()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(status)


def run_node(factory: Callable[[], Node], args: list[str] | None = None) -> int:
    """:func:`run_nodes` for a node that runs alone (its own executable)."""
    return run_nodes([factory], args)


def raise_process_priority(node: Node, priority: int) -> bool:
    """Run every thread of this process (the executor's and the middleware's) with
    SCHED_FIFO at ``priority`` or above, as a realtime control stack does (ros2_control's
    ``thread_priority``). Threads already at or above it are left alone. Returns whether it
    took effect; without the right to it, one warning and normal scheduling."""
    if priority <= 0:
        return False
    try:
        for tid in os.listdir('/proc/self/task'):
            tid = int(tid)
            if os.sched_getscheduler(tid) == os.SCHED_FIFO and \
                    os.sched_getparam(tid).sched_priority >= priority:
                continue
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
    except (PermissionError, OSError) as err:
        node.get_logger().warning(f'realtime priority {priority} refused ({err}): running '
                                  'with normal scheduling (grant CAP_SYS_NICE or an rtprio '
                                  'limit, or set timing.realtime_priority:=0)')
        return False
    node.get_logger().info(f'running with SCHED_FIFO priority {priority}')
    return True


class CountingPublisher:
    """A publisher that counts what it sent (reported at shutdown, checked against bags)."""

    def __init__(self, publisher) -> None:
        self.publisher = publisher
        self.count = 0

    def publish(self, msg) -> None:
        try:
            self.publisher.publish(msg)
        except RCLError:
            # Ctrl-C / SIGTERM: rclpy's handler shuts the context down at once, and a
            # callback still running publishes into it; nothing can be sent any more
            if rclpy.ok():
                raise
            return
        self.count += 1

    def __getattr__(self, name):
        return getattr(self.publisher, name)


def report_published(node: Node, publishers, flush_s: float = 1.0) -> None:
    """At shutdown: give reliable readers (a recorder) up to ``flush_s`` in all to
    acknowledge the last messages, then log ``published: <topic>=<count>, ...`` (tests
    compare it with bag counts); a writer still unacknowledged then is named. Never
    called from a callback: waiting there would stall the loop."""
    from rclpy.duration import Duration
    deadline = time.monotonic() + flush_s
    unacked = []
    for pub in publishers:
        left = max(0.0, deadline - time.monotonic())
        try:
            if not pub.wait_for_all_acked(Duration(seconds=left)):
                unacked.append(pub.topic_name)
        except RCLError as err:         # context shut down (not by our signals): no flush
            node.get_logger().warning(f'could not wait for acknowledgements: {err}')
            break
    if unacked:
        node.get_logger().warning(f'not acknowledged within {flush_s:g} s: '
                                  + ', '.join(unacked))
    counts = ', '.join(f'{p.topic_name}={p.count}' for p in publishers)
    node.get_logger().info(f'published: {counts}')


#: the start handshake's service: a Trigger whose reply message is a JSON object of this
#: node's loop writers and of its readers, {'writers': {topic: subscriptions matched},
#: 'readers': {topic: publishers matched}}
MATCHED_SERVICE = '~/matched_subscriptions'


class CountingNode(Node):
    """A Node whose loop publishers count what they send; the counts are logged at
    shutdown (``published: topic=count, ...``), so tests can check a bag against them.

    ``~/matched_subscriptions`` answers how many subscriptions each loop writer has
    matched, and how many publishers each of its readers has: a runner starts the loop
    only once every writer has matched every reader it knows of and every reader every
    writer (DDS matches each side on its own discovery message, so one side can match
    before the other: what is sent in between is lost)."""

    def __init__(self, name: str, **kwargs) -> None:
        self._published: list[CountingPublisher] = []
        super().__init__(name, **kwargs)
        from std_srvs.srv import Trigger
        self.create_service(Trigger, MATCHED_SERVICE, self._on_matched_request)

    def _on_matched_request(self, request, response):
        import json
        response.success = True
        response.message = json.dumps({
            'writers': {p.topic_name: p.get_subscription_count() for p in self._published},
            'readers': {s.topic_name: s.get_publisher_count() for s in self.subscriptions}})
        return response

    def create_counted_publisher(self, msg_type, topic: str, qos_profile) -> CountingPublisher:
        """create_publisher, counted."""
        counted = CountingPublisher(self.create_publisher(msg_type, topic, qos_profile))
        self._published.append(counted)
        return counted

    def destroy_node(self) -> None:
        report_published(self, self._published)
        super().destroy_node()


class NodeDiagnostics:
    """``/diagnostics`` of a node, once a second (diagnostic_updater's convention: a
    DiagnosticArray with one status per task, named ``<node>: <task>``):

    * ``problems``: the worst level of what the node reported within the window (rejected
      inputs by reason, stalled inputs, watchdog trips...), the latest texts, and every
      kind's count so far; back to OK one window after the last report;
    * ``output``: messages per second on each topic it publishes, plus what ``status()``
      adds as (level, message, values) - loop rate, late steps, watchdog state.
    """

    WINDOW_S = 2.5

    def __init__(self, node: Node, warn: Throttled, status: Callable | None = None,
                 published: Sequence = (), hardware_id: str = 'twolink') -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        self._node = node
        self._warn = warn
        self._status = status
        self._published = published
        self._hardware_id = hardware_id
        self._rates = RateMeter()
        self._tasks: list[tuple[str, Callable, str]] = []
        self._pub = node.create_publisher(DiagnosticArray, '/diagnostics', 10)
        node.create_timer(1.0, self.publish, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def add_task(self, name: str, status: Callable, hardware_id: str | None = None) -> None:
        """One more task: ``status()`` -> (level, message, values), as ``<node>: name``."""
        self._tasks.append((name, status, hardware_id or self._hardware_id))

    def statuses(self, now: float) -> list[tuple[str, int, str, dict, str]]:
        """(task, level, message, values, hardware id) of every task now."""
        log = self._warn.log
        active = log.active(now, self.WINDOW_S)
        text = '; '.join(p.text for _, p in active[:3]) or 'no problems'
        problems = ('problems', log.level(now, self.WINDOW_S), text,
                    {key: str(p.count) for key, p in log.problems.items()}, self._hardware_id)
        rates = self._rates.update({p.topic_name: p.count for p in self._published}, now)
        values = {f'{topic} [msg/s]': f'{rate:.1f}' for topic, rate in rates.items()}
        level, message = 0, 'running'
        if self._status is not None:
            level, message, extra = self._status()
            values.update({k: str(v) for k, v in extra.items()})
        out = [problems, ('output', level, message, values, self._hardware_id)]
        for name, status, hardware_id in self._tasks:
            level, message, values = status()
            out.append((name, level, message, {k: str(v) for k, v in values.items()},
                        hardware_id))
        return out

    def publish(self) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from diagnostic_msgs.msg import DiagnosticStatus
        from diagnostic_msgs.msg import KeyValue
        msg = DiagnosticArray()
        msg.header.stamp = self._node.get_clock().now().to_msg()
        for task, level, message, values, hardware_id in self.statuses(time.monotonic()):
            msg.status.append(DiagnosticStatus(
                level=bytes([level]), name=f'{self._node.get_name()}: {task}',
                message=message, hardware_id=hardware_id,
                values=[KeyValue(key=k, value=v) for k, v in values.items()]))
        try:
            self._pub.publish(msg)
        except RCLError:
            if rclpy.ok():
                raise


class InputWatch:
    """Watches one input stream: warns when it stops after having flowed (its publisher
    died or stopped), says when it resumes, and warns when the topic has more publishers
    than the one expected (their messages could disturb the loop)."""

    def __init__(self, node: Node, topic: str, warn: Throttled, stall_s: float = 1.0,
                 expected_publishers: int = 1) -> None:
        self._node = node
        self._topic = topic
        self._warn = warn
        self._stall_s = stall_s
        self._expected = expected_publishers
        self._last: float | None = None
        self._stalled = False
        self._crowded = False
        node.create_timer(0.25, self._check, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def seen(self) -> None:
        """Call for every accepted message."""
        now = time.monotonic()
        if self._stalled:
            self._stalled = False
            self._node.get_logger().info(f'{self._topic}: messages again after '
                                         f'{now - self._last:.1f} s')
        self._last = now

    def _check(self) -> None:
        if self._last is not None:
            idle = time.monotonic() - self._last
            if idle > self._stall_s:
                self._stalled = True
                self._warn.warn(f'stall|{self._topic}', f'no {self._topic} for {idle:.1f} s '
                                '(publisher stopped or gone?): waiting')
        count = self._node.count_publishers(self._topic)
        if count > self._expected and not self._crowded:
            self._warn.warn(f'crowd|{self._topic}', f'{count} publishers on {self._topic}, '
                            f'expected {self._expected}: messages from the others can '
                            'disturb the loop')
        self._crowded = count > self._expected


class StampedInput:
    """One stamped input stream: parse, order gate (:class:`StampGate`), stall watch
    (:class:`InputWatch`) and throttled rejection in one place, for every node."""

    def __init__(self, node: Node, topic: str, warn: Throttled, period_ns: int,
                 field: str = 'header.stamp', max_gap_steps: int = 0) -> None:
        self.topic = topic
        self.gate = StampGate(period_ns, max_gap_steps=max_gap_steps)
        self._watch = InputWatch(node, topic, warn)
        self._warn = warn
        self._field = field

    def accept(self, parse: Callable[[], tuple]) -> tuple | None:
        """``parse()`` -> (stamp_ns, payload); returns (verdict, stamp_ns, payload) for a
        new sample or a restart, ``None`` for a rejected message or a duplicate."""
        try:
            stamp, payload = parse()
            verdict = self.gate.check(stamp, self._field)
        except MessageError as err:
            self._warn.reject(self.topic, err)
            return None
        if verdict == 'duplicate':
            return None
        self._watch.seen()
        return verdict, stamp, payload
