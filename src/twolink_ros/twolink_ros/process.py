"""A twolink node process: the canonical main for one node or several under one
executor (demo_nodes_py's, with a clean exit on Ctrl-C/SIGTERM and exit status 2 for a
bad parameter), the executor, signals as a stop request, the waiting-message sweep and
the realtime priority. What the nodes themselves share is :mod:`twolink_ros.node_support`."""
from __future__ import annotations

from collections.abc import Callable
from collections.abc import Iterator
from collections.abc import Sequence
from contextlib import contextmanager
import faulthandler
import os
import signal
import sys
import threading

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
from twolink_ros import intra_process
from twolink_ros.fastdds import use_graph_profile
from twolink_ros.node_support import CountingNode
from twolink_ros.node_support import Throttled
from twolink_ros.node_support import flush_published
from twolink_ros.rclpy_compat import RCLError
from twolink_ros.rclpy_compat import raised_in_take
from twolink_ros.rclpy_compat import take_waiting

EXIT_BAD_PARAMETER = 2
#: ``kill -USR1 <pid>`` of a node process writes every thread's Python stack to its
#: stderr (its log under a runner): a node that stops answering can show where it is
#: (:meth:`twolink_runner.session.GraphSession.call` asks for it on a service timeout)
STACK_DUMP_SIGNAL = signal.SIGUSR1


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


#: ``TWOLINK_INTRA_PROCESS=0`` keeps the messages between composed nodes on DDS (to
#: compare: ``benchmarks/graph_speed.py``)
INTRA_PROCESS_VARIABLE = 'TWOLINK_INTRA_PROCESS'


def use_intra_process(node_count: int, env=None) -> bool:
    """Whether a process of ``node_count`` nodes hands their messages to each other
    directly (:mod:`twolink_ros.intra_process`): with more than one node, unless
    :data:`INTRA_PROCESS_VARIABLE` is ``0``, and only with twolink's Fast DDS profile
    (its composed variant keeps DDS from delivering them a second time; a profile of the
    user's own keeps every message on DDS). Sets the profile either way."""
    env = os.environ if env is None else env
    wanted = node_count > 1 and env.get(INTRA_PROCESS_VARIABLE, '1') != '0'
    ours = use_graph_profile(env, composed=wanted)
    return wanted and ours


#: after its nodes are destroyed a process has this long to finish shutting down the
#: middleware before it exits anyway (seen once in a loaded suite: a node hung past its
#: final flush until the runner's SIGKILL)
EXIT_STALL_S = 5.0


def _exit_stalled(status: int) -> None:
    sys.stderr.write(f'[WARN] middleware shutdown stalled for {EXIT_STALL_S:g} s after '
                     f'every node was destroyed: exiting with status {status}\n')
    sys.stderr.flush()
    os._exit(status)


def flush_nodes(nodes, flush_s: float = 1.0) -> None:
    """Every node's writers flushed at once (one bound for the process: a reader killed
    with its process never acknowledges, and one node after another each waited its
    own second for it), before any node is destroyed; each node then reports its counts
    (:class:`twolink_ros.node_support.CountingNode`)."""
    counted = [node for node in nodes if isinstance(node, CountingNode)]
    try:
        unacked = set(flush_published([pub for node in counted
                                       for pub in node.counted_publishers], flush_s))
    except RCLError as err:         # context shut down (not by our signals): no flush
        if nodes:
            nodes[0].get_logger().warning(f'could not wait for acknowledgements: {err}')
        unacked = set()
    for node in counted:
        node.flushed([pub.topic_name for pub in node.counted_publishers
                      if pub.topic_name in unacked])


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
    faulthandler.register(STACK_DUMP_SIGNAL, all_threads=True)
    # the profile: `ros2 run` too, not only under a runner
    intra = intra_process.install() if use_intra_process(len(factories)) else None
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    context = rclpy.get_default_context()
    nodes: list[Node] = []
    status = 0
    try:
        for factory in factories:
            nodes.append(factory())
        if intra is not None:
            nodes[0].get_logger().info(f'{len(nodes)} nodes in this process: messages '
                                       'between them are handed over in the process')
        elif len(nodes) > 1 and os.environ.get(INTRA_PROCESS_VARIABLE, '1') != '0':
            nodes[0].get_logger().info(
                f'{len(nodes)} nodes in this process: messages between them go over DDS '
                '(the Fast DDS profile named in the environment is not twolink\'s, so '
                'its participant would deliver them a second time)')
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
        # the nodes' last flush (node_support.flush_published: up to 1 s) comes on top
        failing = sys.exc_info()[0] is not None          # a bug propagating: status 1
        guard = threading.Timer(EXIT_STALL_S + 1.0, _exit_stalled,
                                (1 if failing else status,))
        guard.daemon = True
        guard.start()
        flush_nodes(nodes)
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


@contextmanager
def process_priority(node: Node, priority: int) -> Iterator[bool]:
    """:func:`raise_process_priority` for the ``with`` block, then every thread it raised
    back to the scheduling it had: for a process that is a realtime loop for a while
    only (the runner's identification program in the controller's place, whose analysis
    afterwards must not run at SCHED_FIFO). Yields whether it took effect."""
    before = {}
    for tid in os.listdir('/proc/self/task'):
        try:
            before[int(tid)] = (os.sched_getscheduler(int(tid)), os.sched_getparam(int(tid)))
        except OSError:
            pass                      # the thread ended meanwhile
    raised = raise_process_priority(node, priority)
    try:
        yield raised
    finally:
        if raised:
            for tid, (policy, param) in before.items():
                try:
                    os.sched_setscheduler(tid, policy, param)
                except OSError:
                    pass              # ended meanwhile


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
