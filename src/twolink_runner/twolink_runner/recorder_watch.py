"""A session's recorder as the probe sees it: what it is started with, which topics it
records, when it has subscribed them all, and how far it has written the run
(``recorder/progress``). Every wait is on an event, through the session's spin."""
from __future__ import annotations

from collections.abc import Callable
from collections.abc import Sequence

from rosgraph_msgs.msg import Clock as ClockMsg

from twolink_core import interfaces
from twolink_core.parameter_file import parse_override
from twolink_ros import qos
from twolink_ros.messages import stamp_to_ns
from twolink_runner.processes import eprint


class RecorderWatch:
    """The recorder of a run recorded to ``record_to`` with ``recorder_args``; ``topic``
    qualifies a graph topic, ``spin_until`` is the session's, ``recorder_dead`` says
    whether the recorder's process has died."""

    def __init__(self, probe, topic: Callable[[str], str], spin_until: Callable,
                 record_to: str, recorder_args: Sequence[str], plant_period_ns: int,
                 recorder_dead: Callable[[], bool]) -> None:
        self.probe, self.topic, self.spin_until = probe, topic, spin_until
        self.record_to, self.recorder_args = record_to, list(recorder_args)
        self.plant_period_ns = plant_period_ns
        self.recorder_dead = recorder_dead
        #: the newest stamp the recorder reported written (recorder/progress)
        self.recorded_to_ns: int | None = None
        # only the newest report matters: one deep
        probe.create_subscription(ClockMsg, topic(interfaces.RECORDER_PROGRESS),
                                  self._on_progress, qos.LATEST)

    def _on_progress(self, msg: ClockMsg) -> None:
        self.recorded_to_ns = stamp_to_ns(msg.clock)

    def overrides(self) -> list[str]:
        """The recorder's own -p arguments."""
        return [f'recorder.output:={self.record_to}'] + self.recorder_args

    def selects(self, topic: str) -> bool:
        """Whether the recorder, with its own arguments, records ``topic``."""
        from twolink_core.wire.recording import RecorderConfig
        from twolink_core.wire.recording import selects
        given = dict(parse_override(arg) for arg in self.recorder_args)
        cfg = RecorderConfig.from_dict({k.split('.', 1)[1]: v for k, v in given.items()})
        return selects(cfg, topic, '/')

    def records_states(self) -> bool:
        """Whether it records joint_states (and so reports progress)."""
        return self.selects(self.topic(interfaces.JOINT_STATES))

    def wait_subscribed(self, skip_nodes: Sequence[str], timeout_s: float) -> None:
        """Until the recorder subscribes every loop topic and /clock it records."""
        topics = [self.topic(t) for t in interfaces.RECORDED_TOPICS]
        if interfaces.CONTROLLER_NODE in skip_nodes:     # nobody publishes the terms
            topics.remove(self.topic(interfaces.CONTROLLER_TERMS))

        def subscribed(topic: str) -> bool:
            return any(i.node_name == interfaces.RECORDER_NODE
                       for i in self.probe.get_subscriptions_info_by_topic(topic))
        for topic in (t for t in topics if self.selects(t)):
            self.spin_until(lambda t=topic: subscribed(t), timeout_s,
                            f'the recorder to subscribe {topic}')

    def wait_caught_up(self, stamp_ns: int, timeout_s: float = 30.0) -> None:
        """Until the recorder reports (recorder/progress, every
        :data:`~twolink_core.wire.recording.PROGRESS_EVERY` joint_states) that it has
        written the loop's messages up to ``stamp_ns``, or it died. Stopping the nodes
        before then loses what the recorder had not yet received: a node's exit waits only
        a moment for acknowledgements (in realtime nothing paces the plant on the
        recorder; measured, a starved recorder beside realtime processes kept 961 of 3001
        /clock messages)."""
        from twolink_core.wire.recording import PROGRESS_EVERY
        last_report_ns = stamp_ns - (PROGRESS_EVERY - 1) * self.plant_period_ns
        try:
            self.spin_until(lambda: (self.recorded_to_ns is not None
                                     and self.recorded_to_ns >= last_report_ns)
                            or self.recorder_dead(), timeout_s,
                            f'the recorder to write the run up to {stamp_ns / 1e9:g} s '
                            '(recorder/progress)', allow_dead=True)
        except TimeoutError as err:
            # it lost messages on the way (a reader more than a writer's history behind)
            # and will not report that stamp: stop anyway, and say so
            written = 'nothing' if self.recorded_to_ns is None else \
                f'up to {self.recorded_to_ns / 1e9:g} s'
            eprint(f'warning: {err} (it reported {written}): the bag may lack the end')
