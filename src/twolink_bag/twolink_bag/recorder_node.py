"""Recorder node: writes the graph's topics to a rosbag2 bag (MCAP, metadata v9).

Subscribes every topic (or ``recorder.topics`` / ``recorder.regex``, minus
``recorder.exclude_regex``) with raw, serialized subscriptions: the CDR bytes go to disk
unchanged, with each publisher's offered QoS and the Jazzy type hash. Messages are logged
at the latest simulated time seen on ``/clock`` (what ``ros2 bag record --use-sim-time``
does), or the node clock when ``/clock`` is not recorded. The bag is written by a process
of its own (:mod:`twolink_bag.writer_process`: the MCAP work on another core). Ctrl-C or
SIGTERM closes the bag properly; so does the writer process after a SIGKILL of the
recorder (with what had been handed over); after one of the writer process, ``twolink
bag recover`` rebuilds the bag from what reached the disk.
Parameters: ``recorder.*``.
"""
from __future__ import annotations

from functools import partial
import time

from rclpy.clock import Clock
from rclpy.clock import ClockType
from rclpy.qos import DurabilityPolicy
from rclpy.qos import HistoryPolicy
from rclpy.qos import QoSProfile
from rclpy.qos import ReliabilityPolicy
from rosgraph_msgs.msg import Clock as ClockMsg

from twolink_bag.bagio import TYPESTORE
from twolink_bag.bagio import BagError
from twolink_bag.bagio import BagWriter
from twolink_bag.bagio import make_qos
from twolink_bag.transforms import DESCRIPTION_TOPIC
from twolink_bag.transforms import TF_TOPIC
from twolink_bag.transforms import BagTransforms
from twolink_bag.writer_process import BackgroundBagWriter
from twolink_core import interfaces
from twolink_core.parameter_file import NODE_SECTIONS
from twolink_core.wire.cdr import encode_clock
from twolink_core.wire.cdr import header_stamp_ns
from twolink_core.wire.recording import PROGRESS_EVERY
from twolink_core.wire.recording import selects
from twolink_ros import qos as ros_qos
from twolink_ros.intra_process import IntraProcessNode
from twolink_ros.node_support import CountingPublisher
from twolink_ros.node_support import NodeDiagnostics
from twolink_ros.node_support import Throttled
from twolink_ros.parameters import ConfigParameters
from twolink_ros.process import run_node

RECORDER_NODE = interfaces.RECORDER_NODE
READER_DEPTH = 100_000          # the reader never drops what the writer delivered


def get_message(msgtype: str):
    """The Python class of ``pkg/msg/Name`` (rosidl_runtime_py is not a wheel here)."""
    import importlib
    package, kind, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{package}.{kind}'), name)


class RecorderNode(IntraProcessNode):
    """Raw subscriptions -> :class:`twolink_bag.writer_process.BackgroundBagWriter` (or
    :class:`twolink_bag.bagio.BagWriter` in this thread: ``recorder.writer_process``)."""

    def __init__(self) -> None:
        super().__init__(RECORDER_NODE)
        self._params = ConfigParameters(self, NODE_SECTIONS[RECORDER_NODE],
                                        read_only=('recorder', 'robot'))
        cfg = self._params.configs['recorder']
        self.cfg = cfg
        output = cfg.output or time.strftime('bags/twolink_%Y%m%d_%H%M%S')
        # by default written by a process of its own, on another core
        # (:mod:`twolink_bag.writer_process`)
        writer = BackgroundBagWriter if cfg.writer_process else BagWriter
        self._writer = writer(output, cfg.compression, int(cfg.max_bag_duration_s * 1e9),
                              cfg.max_bag_size_bytes)
        self._states_topic = self._qualify(interfaces.JOINT_STATES)
        # /tf and /robot_description: on by default, subject to the topic selection; made
        # from the joint states by the writer process, or here
        tf, described = (self._selected(t) for t in (TF_TOPIC, DESCRIPTION_TOPIC))
        made = cfg.transforms and (tf or described)
        robot = self._params.configs['robot']
        self._transforms = None
        if made and cfg.writer_process:
            self._writer.add_transforms(self._states_topic, robot, cfg.tf_rate_hz, tf,
                                        described)
        elif made:
            self._transforms = BagTransforms(self._writer, robot, cfg.tf_rate_hz, tf,
                                             described)
        self._subs: dict[str, object] = {}
        for topic, ours in ((TF_TOPIC, tf), (DESCRIPTION_TOPIC, described)):
            if made and ours:
                self._subs[topic] = None           # written, never subscribed
        self._clock_ns = -1
        self._warn = Throttled(self)
        self._diagnostics = NodeDiagnostics(self, self._warn, self._status)
        self.received = 0
        self._states_written = 0
        self._closing = False
        self._failed: str | None = None           # why the bag writer stopped, if it did
        # counted: a report after the context shut down (the last sweep at exit) is
        # dropped, not raised out of a timer callback
        self._progress_pub = CountingPublisher(self.create_publisher(
            ClockMsg, interfaces.RECORDER_PROGRESS, ros_qos.LOOP))
        self.create_timer(cfg.discovery_period_s, self._tick,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._discover()
        self.get_logger().info(f'recording to {output}' + (
            f' (bag writer: process {self._writer.pid})' if cfg.writer_process else ''))

    def _qualify(self, topic: str) -> str:
        if topic.startswith('/'):
            return topic
        ns = self.get_namespace().rstrip('/')
        return f'{ns}/{topic}'

    def _selected(self, topic: str) -> bool:
        return selects(self.cfg, topic, self.get_namespace())

    def _tick(self) -> None:
        """Discover new topics; hand what waits to the bag writer (a slow topic's
        messages reach it within a discovery period, not only with a full batch)."""
        if self._failed:
            return
        self._discover()
        try:
            self._writer.flush()
        except BagError as err:
            self._stop_recording(err)

    def _discover(self) -> None:
        for topic, types in self.get_topic_names_and_types():
            if topic in self._subs or not self._selected(topic):
                continue
            infos = self.get_publishers_info_by_topic(topic)
            if not infos or len(types) != 1:
                continue                   # wait for a publisher (and one type)
            msgtype = types[0]
            if msgtype not in TYPESTORE.fielddefs:
                self._warn.warn('type' + topic, f'{topic}: type {msgtype} not recordable')
                continue
            offered = [i.qos_profile for i in infos]
            reliable = all(q.reliability == ReliabilityPolicy.RELIABLE for q in offered)
            durable = all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered)
            qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=READER_DEPTH,
                             reliability=(ReliabilityPolicy.RELIABLE if reliable
                                          else ReliabilityPolicy.BEST_EFFORT),
                             durability=(DurabilityPolicy.TRANSIENT_LOCAL if durable
                                         else DurabilityPolicy.VOLATILE))
            try:
                self._writer.add_topic(topic, msgtype, [
                    make_qos(q.reliability == ReliabilityPolicy.RELIABLE,
                             q.durability == DurabilityPolicy.TRANSIENT_LOCAL, q.depth,
                             q.history == HistoryPolicy.KEEP_ALL) for q in offered])
            except BagError as err:
                self._warn.warn('add' + topic, str(err))
                continue
            is_clock = topic == '/clock'
            self._subs[topic] = self.create_subscription(
                get_message(msgtype), topic, partial(self._on_message, topic, is_clock), qos,
                raw=True)
            self.get_logger().info(f'recording {topic} [{msgtype}]')

    def _on_message(self, topic: str, is_clock: bool, data: bytes) -> None:
        if self._failed:
            return
        if is_clock:
            self._clock_ns = header_stamp_ns(data)
        # the graph's time (/clock) as log time; messages before the first /clock (topic
        # discovery, parameter events) at 0, where that time starts: one time base, in
        # order (a wall-clock stamp there would put them decades after the run)
        stamp = self._clock_ns if self._clock_ns >= 0 else 0
        try:
            self._writer.write(topic, stamp, data)
            self.received += 1
            if topic == self._states_topic:
                self._joint_states(topic, stamp, data)
        except BagError as err:
            self._stop_recording(err)

    def _joint_states(self, topic: str, stamp: int, data: bytes) -> None:
        if self._transforms is not None:
            warning = self._transforms.take(topic, stamp, data)
            if warning:
                self._warn.warn('tf', warning)
        self._states_written += 1
        if self._states_written % PROGRESS_EVERY == 0 and not self._closing:
            self._progress_pub.publish(encode_clock(header_stamp_ns(data)))

    def _stop_recording(self, err: BagError) -> None:
        """The bag writer failed (its process died, a disk error): say why, once, and leave
        the graph's recording endpoints, so a lockstep plant pacing on this recorder sees
        it go and steps on; the graph itself goes on."""
        self._failed = str(err)
        self.get_logger().error(f'recording stopped: {err}')
        for topic, sub in list(self._subs.items()):
            if sub is not None:
                self.destroy_subscription(sub)
                self._subs[topic] = None
        self.destroy_publisher(self._progress_pub.publisher)

    def destroy_node(self) -> None:
        # what the writers had delivered (and so were acknowledged for) but no callback
        # took yet goes into the bag too, handed over in this process or from DDS: a
        # stopping graph loses nothing to timing
        self._closing = True                      # the context may be shut down already
        for sub in self._subs.values():
            if sub is not None:
                for data in self.take_waiting(sub):
                    sub.callback(data)
        try:
            path = self._writer.close()
        except BagError as err:
            self.get_logger().error(f'bag not closed: {err}')
        else:
            counts = ', '.join(f'{t}: {n}' for t, n in sorted(self._writer.counts.items()))
            self.get_logger().info(f'bag closed: {path} ({self.received} messages; '
                                   f'{counts})')
        super().destroy_node()

    def _status(self) -> tuple[int, str, dict]:
        """``/diagnostics`` output task: what was written (ERROR once recording stopped)."""
        values = {'messages received': self.received,
                  'topics': sum(1 for v in self._subs.values() if v)}
        if self._failed:
            return 2, f'recording stopped: {self._failed}', values
        return 0, 'recording', values


def main(args=None) -> int:
    return run_node(RecorderNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
