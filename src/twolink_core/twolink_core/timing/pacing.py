"""The plant's and the bridge's protocol state machines, ROS-free (the nodes only feed
them times and messages and act on what they answer). All times are monotonic seconds.

* :class:`StartGate`: the plant starts once asked to and once the graph has stayed
  matched for a settle time.
* :func:`missing_loop_ends`: the start handshake's first half: which end of the loop's
  wiring (a node's writer or reader of a loop topic) the graph does not show yet.
* :func:`unmatched_writers`: its second half: which node's writer has not yet matched
  every reader the runner knows of (a sample it sent now would be lost to them), and
  which node's reader has not yet matched every writer (a sample it got now would be
  dropped: a reader takes nothing from a writer it has not matched).
* :class:`LockstepStep`: a lockstep control step waits for one voltage per joint; after
  a watchdog limit the missing ones are taken as 0 V.
* :class:`RecorderPacing`: a recorder that reports progress paces the lockstep plant (it
  never runs more than a lag ahead of what was written), one that stops reporting is
  ignored after a timeout until it reports again.
* :class:`RealtimeClock`: which plant steps are due by the wall clock, catching up at most
  a number at once, with late and dropped steps counted.
* :class:`InputHold`: realtime backstop on the plant's input: a voltage older than the
  timeout goes to 0 V.
* :class:`CommandWatchdog`: the bridge's watchdog (lockstep: per control step; realtime:
  per joint, armed by its first command).
* :class:`TrippedPace`: lockstep with that watchdog tripped: its 0 V answers at most one
  per plant period of wall time.
"""
from __future__ import annotations

from dataclasses import dataclass
from dataclasses import field
import math


class StartGate:
    """Start once requested and once the graph has been ready for ``settle_s``."""

    def __init__(self, requested: bool, settle_s: float) -> None:
        self.requested = requested
        self.settle_s = settle_s
        self.started = False
        self._ready_since: float | None = None

    def request(self) -> bool:
        """A start request (the ``~/start`` service); False if already running."""
        self.requested = True
        return not self.started

    def poll(self, graph_ready: bool, now: float) -> bool:
        """Whether to start now (true once; afterwards :attr:`started`)."""
        if self.started or not self.requested:
            return False
        if not graph_ready:
            self._ready_since = None
            return False
        if self._ready_since is None:
            self._ready_since = now
        if now - self._ready_since < self.settle_s:
            return False
        self.started = True
        return True


def missing_loop_ends(wiring: dict[str, tuple[str, tuple[str, ...]]], nodes,
                      ends: dict[str, tuple[set[str], set[str]]]) -> list[str]:
    """``topic: written by node`` / ``topic: read by node`` for every end of ``wiring``
    ({topic: (writer node, reader nodes)}, :data:`twolink_core.interfaces.LOOP_WIRING`)
    that ``ends`` ({topic: (writer node names, reader node names)}, as the graph shows
    them) lacks. Only the wires between two of ``nodes`` (the loop's nodes in this
    arrangement) count: a test that stands in for a node, or a device for the plant, has
    its own wires."""
    nodes = set(nodes)
    missing = []
    for topic, (writer, readers) in wiring.items():
        if writer not in nodes:
            continue
        writers_seen, readers_seen = ends.get(topic, (set(), set()))
        if writer not in writers_seen:
            missing.append(f'{topic}: written by {writer}')
        missing.extend(f'{topic}: read by {reader}' for reader in readers
                       if reader in nodes and reader not in readers_seen)
    return missing


def unmatched_writers(reported: dict[str, dict[str, dict[str, int]]],
                      readers: dict[str, int], writers: dict[str, int] | None = None
                      ) -> list[str]:
    """``node: topic (matched/known)`` for every writer with fewer matched subscriptions
    than the readers known on its topic (a topic nobody reads needs none), and
    ``node: reads topic (matched/known)`` for every reader with fewer matched publishers
    than the writers known on its topic. ``reported``: {node: {'writers': {topic: matched
    subscriptions}, 'readers': {topic: matched publishers}}} (a node's
    ``~/matched_subscriptions`` answer); ``readers``/``writers``: {topic: known}."""
    writers = writers or {}
    short = []
    for node, ends in sorted(reported.items()):
        for topic, matched in sorted(ends.get('writers', {}).items()):
            known = readers.get(topic, 0)
            if matched < known:
                short.append(f'{node}: {topic} ({matched}/{known})')
        for topic, matched in sorted(ends.get('readers', {}).items()):
            known = writers.get(topic, 0)
            if matched < known:
                short.append(f'{node}: reads {topic} ({matched}/{known})')
    return short


class LockstepStep:
    """One lockstep control step: which joints' voltages have arrived since it began."""

    def __init__(self, joints: int = 2) -> None:
        self.joints = joints
        self.since: float | None = None           #: when the step began waiting
        self.fresh = [False] * joints
        self.steps = 0                            #: control steps taken
        self.longest_wait_s = 0.0                 #: longest wait of one for its voltages

    @property
    def waiting(self) -> bool:
        """Whether a control step waits for its voltages."""
        return self.since is not None

    def begin(self, now: float) -> None:
        """The plant published a control step and now waits for its voltages."""
        self.since = now
        self.fresh = [False] * self.joints

    def arrived(self, joint: int) -> bool:
        """A voltage for ``joint`` arrived; True when every joint has one."""
        if self.since is None:
            return False
        self.fresh[joint] = True
        return all(self.fresh)

    def missing(self) -> list[int]:
        """Joints still without a voltage."""
        return [j for j in range(self.joints) if not self.fresh[j]]

    def overdue(self, now: float, limit_s: float) -> bool:
        """Whether the step has waited longer than ``limit_s``."""
        return self.since is not None and now - self.since > limit_s

    def done(self, now: float | None = None) -> None:
        """The step was taken (at ``now``: counted in :attr:`steps` and
        :attr:`longest_wait_s`)."""
        if now is not None and self.since is not None:
            self.steps += 1
            self.longest_wait_s = max(self.longest_wait_s, now - self.since)
        self.since = None


class RecorderPacing:
    """Flow control on a recorder's progress reports (zero loss in lockstep).

    States: no recorder reports (free); following (the plant may run at most
    ``max_lag_ns`` ahead of the newest written stamp); held (an advance waits); ignored
    (the recorder made no progress for ``timeout_s`` while holding: stepping on without it
    until it reports again).
    """

    def __init__(self, max_lag_ns: int, timeout_s: float) -> None:
        self.max_lag_ns = max_lag_ns
        self.timeout_s = timeout_s
        self.written_ns: int | None = None
        self.held_since: float | None = None
        self.ignored = False

    @property
    def held(self) -> bool:
        """Whether an advance waits for the recorder."""
        return self.held_since is not None

    def progress(self, stamp_ns: int) -> bool:
        """A progress report; True if the recorder was being ignored (it is back)."""
        self.written_ns = stamp_ns
        back = self.ignored
        self.ignored = False
        return back

    def gone(self) -> None:
        """The recorder left the graph: stop pacing on it."""
        self.written_ns = None

    def behind(self, next_stamp_ns: int) -> bool:
        """Whether the recorder is too far behind for the plant to publish this stamp."""
        if self.written_ns is None or self.ignored:
            return False
        return next_stamp_ns - self.written_ns > self.max_lag_ns

    def hold(self, now: float) -> None:
        """An advance waits for the recorder (from ``now`` on, if not held already)."""
        if self.held_since is None:
            self.held_since = now

    def release(self) -> None:
        """The held advance is taken."""
        self.held_since = None

    def stalled(self, now: float) -> bool:
        """Whether the hold has lasted longer than the timeout; if so the recorder is
        ignored from now on (until its next report) and the hold released."""
        if self.held_since is None or now - self.held_since <= self.timeout_s:
            return False
        self.ignored = True
        self.held_since = None
        return True


@dataclass
class RealtimeStats:
    """Figures of a realtime plant: steps taken, late and dropped ones, worst lateness."""

    steps: int = 0
    late: int = 0
    dropped: int = 0
    max_lateness_s: float = 0.0


@dataclass
class RealtimeClock:
    """Steps due by the wall clock since ``origin``, at ``period_s``.

    Due steps are rounded, not floored, so a tick a little early still finds its step
    due (floored, jitter around the due time would take 0 steps, then 2). At most
    ``max_catch_up`` steps are taken at once; beyond that the clock gives the rest up
    (dropped) and moves its origin, so simulated time falls behind rather than bursting.
    """

    origin: float
    period_s: float
    max_catch_up: int = 20
    stats: RealtimeStats = field(default_factory=RealtimeStats)

    def due(self, steps_taken: int, now: float) -> int:
        """How many steps to take now."""
        behind = int((now - self.origin) / self.period_s + 0.5) - steps_taken
        if behind > self.max_catch_up:
            self.stats.dropped += behind - self.max_catch_up
            self.origin += (behind - self.max_catch_up) * self.period_s
            behind = self.max_catch_up
        return max(behind, 0)

    def taken(self, step: int, now: float) -> None:
        """Step ``step`` (counting from 1) was taken at ``now``."""
        lateness = now - (self.origin + step * self.period_s)
        self.stats.steps += 1
        self.stats.max_lateness_s = max(self.stats.max_lateness_s, lateness)
        if lateness > self.period_s:
            self.stats.late += 1


class InputHold:
    """Realtime backstop: a joint whose voltage is older than ``timeout_s`` gets 0 V."""

    def __init__(self, timeout_s: float, joints: int = 2) -> None:
        self.timeout_s = timeout_s
        self.received_at: list[float | None] = [None] * joints

    def received(self, joint: int, now: float) -> None:
        """A voltage for ``joint`` arrived."""
        self.received_at[joint] = now

    def expired(self, now: float, voltages) -> list[int]:
        """Joints with a non-zero voltage older than the timeout."""
        return [j for j, at in enumerate(self.received_at)
                if voltages[j] != 0.0 and at is not None and now - at > self.timeout_s]


class TrippedPace:
    """Lockstep with the bridge's watchdog tripped (the controller gone): the bridge
    answers each control step with 0 V itself, and unpaced the plant would step as fast as
    the CPU allows, flooding every reader of the loop (seen beside a busy core: the
    trajectory generator fell dozens of steps behind and lost samples, and a restarted
    controller was not in the graph after 60 s). So these answers go out at most one per
    ``period_s`` of wall time: the simulation runs on in real time while nothing controls
    it. :meth:`request` answers now or owes; :meth:`due` pays what is owed once the period
    has passed; :meth:`take` hands a joint's owed step to a command that came in time."""

    def __init__(self, period_s: float) -> None:
        self.period_s = period_s
        self.owed: list[int] = []
        self._next = -math.inf

    def request(self, joints: list[int], now: float) -> list[int]:
        """A control step whose ``joints`` the watchdog answers: those to answer now."""
        if not joints:
            return []
        if now >= self._next and not self.owed:
            self._next = now + self.period_s
            return list(joints)
        self.owed = sorted(set(self.owed) | set(joints))
        return []

    def due(self, now: float) -> list[int]:
        """The owed answers, once their time has come."""
        if not self.owed or now < self._next:
            return []
        out, self.owed = self.owed, []
        self._next = now + self.period_s
        return out

    def take(self, joint: int) -> bool:
        """Whether ``joint``'s step was owed (then the caller answers it, not the pace)."""
        if joint in self.owed:
            self.owed.remove(joint)
            return True
        return False

    def clear(self) -> None:
        self.owed = []
        self._next = -math.inf


class CommandWatchdog:
    """The bridge's watchdog over the controller's commands.

    Lockstep: after a control step's encoder sample, each joint waits for one command;
    one that has not come within the timeout trips the joint (0 V, and while tripped the
    bridge answers each step with 0 V at once). Realtime: a joint trips when its last
    command is older than the timeout, once armed by its first command (before that the
    output is 0 V anyway). A command untrips the joint.
    """

    def __init__(self, lockstep: bool, timeout_s: float, joints: int = 2) -> None:
        self.lockstep = lockstep
        self.timeout_s = timeout_s
        self.tripped = [False] * joints
        self.awaiting = [False] * joints
        self.awaiting_since = 0.0
        self.last_command: list[float | None] = [None] * joints
        self.forwarded = [False] * joints       # a command of this joint went out

    def reset(self) -> None:
        """A new lockstep timeline (the plant restarted at t = 0): nothing tripped or
        awaited from the old one (in realtime it would also disarm the watchdog until the
        next command, so the bridge does not call it there). A trip left over
        from the old timeline would answer the new plant's first steps with 0 V at once,
        ahead of the controller's commands (which the watchdog then drops as 'resumed' and
        'unsolicited'), and the restarted run would no longer be the offline one."""
        joints = len(self.tripped)
        self.tripped = [False] * joints
        self.awaiting = [False] * joints
        self.last_command = [None] * joints
        self.forwarded = [False] * joints

    def control_step(self, now: float) -> list[int]:
        """Lockstep: a control step's sample went out; returns the tripped joints, to be
        answered with 0 V at once (the others now await a command)."""
        answer_now = []
        for j in range(len(self.tripped)):
            if self.tripped[j]:
                answer_now.append(j)
            else:
                self.awaiting[j] = True
        self.awaiting_since = now
        return answer_now

    def command(self, joint: int, now: float) -> str:
        """A command for ``joint``: 'resumed' (it was tripped; in lockstep that step was
        answered already, so drop it), 'first' (the joint's first command to go out since
        the start or a reset: the loop is closed through the bridge), 'forward', or
        'unsolicited' (lockstep, outside a control step: drop it)."""
        self.last_command[joint] = now
        if self.tripped[joint]:
            self.tripped[joint] = False
            return 'resumed'
        if self.lockstep and not self.awaiting[joint]:
            return 'unsolicited'
        self.awaiting[joint] = False
        if not self.forwarded[joint]:
            self.forwarded[joint] = True
            return 'first'
        return 'forward'

    def check(self, now: float) -> list[int]:
        """Joints that trip now (output 0 V)."""
        out = []
        for j in range(len(self.tripped)):
            if self.lockstep:
                late = self.awaiting[j] and now - self.awaiting_since > self.timeout_s
            else:
                last = self.last_command[j]
                late = not self.tripped[j] and last is not None and \
                    now - last > self.timeout_s
            if late:
                self.awaiting[j] = False
                self.tripped[j] = True
                out.append(j)
        return out
