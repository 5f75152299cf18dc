"""The running graph served live over the Foxglove WebSocket protocol (``twolink up
--foxglove``), with foxglove-sdk.

From the session's probe (in the runner's process, never in the loop's), at
``rate_hz`` of graph time: the loop's writers publish the streams it shows decimated at
the source (``timing.live_feed_hz``, which ``twolink up --foxglove`` sets to the rate:
``live/<topic>``, the first sample of each period, :class:`twolink_ros.node_support.
LiveFeed`), so no 1 kHz stream leaves the graph's process for the view:

* ``/tf``: ``foxglove.FrameTransforms`` base_link -> link1 -> link2 -> tip, computed from
  ``joint_states`` with the URDF's own tree (:func:`twolink_core.model.urdf.joint_transforms`);
* ``/scene``: ``foxglove.SceneUpdate`` drawing the two links as boxes in their frames,
  and ``/robot_description``: the URDF (both once a second, for late subscribers); while
  a push acts at the tip (``plant/tip_wrench``), an arrow of its force ending at the tip
  (5 cm per newton), with every ``/tf``;
* the loop's signals as JSON, on channels named after the loop's topics:
  ``/twolink/joint_states`` and ``reference`` (name, position, velocity, effort),
  ``joint1/pwm``, ``joint2/pwm`` and ``controller/terms`` (by term and joint), for the
  Plot panels (the encoder and voltage topics have no feed);
* ``/log``: ``foxglove.Log`` from ``/rosout``.

Messages are JSON with Foxglove's schema names (the app draws ``foxglove.*`` whatever the
encoding), stamped with graph time. The server binds 127.0.0.1 unless told otherwise.
"""
from __future__ import annotations

import json
import math

from twolink_core import interfaces
from twolink_core.errors import StartupError
from twolink_core.model.kinematics import forward
from twolink_core.model.urdf import joint_transforms
from twolink_core.model.urdf import urdf_text
from twolink_core.wire.cdr import decode_float64
from twolink_core.wire.cdr import decode_float64_multiarray
from twolink_core.wire.cdr import decode_joint_state
from twolink_core.wire.cdr import header_stamp_ns

#: how many samples a feed reader keeps for the view (at 50 Hz of graph time and 5 x real
#: time, 250 a second come)
FEED_DEPTH = 100
#: Foxglove log levels by rcl_interfaces/Log level
LOG_LEVELS = {10: 1, 20: 2, 30: 3, 40: 4, 50: 5}
VECTOR = {'type': 'object', 'properties': {k: {'type': 'number'} for k in 'xyz'}}
QUATERNION = {'type': 'object', 'properties': {k: {'type': 'number'} for k in 'xyzw'}}
TIME = {'type': 'object', 'properties': {'sec': {'type': 'integer'},
                                         'nsec': {'type': 'integer'}}}
SCHEMAS = {
    'foxglove.FrameTransforms': {'type': 'object', 'properties': {'transforms': {
        'type': 'array', 'items': {'type': 'object', 'properties': {
            'timestamp': TIME, 'parent_frame_id': {'type': 'string'},
            'child_frame_id': {'type': 'string'}, 'translation': VECTOR,
            'rotation': QUATERNION}}}}},
    'foxglove.SceneUpdate': {'type': 'object', 'properties': {
        'deletions': {'type': 'array'}, 'entities': {'type': 'array'}}},
    'foxglove.Log': {'type': 'object', 'properties': {
        'timestamp': TIME, 'level': {'type': 'integer'}, 'message': {'type': 'string'},
        'name': {'type': 'string'}, 'file': {'type': 'string'}, 'line': {'type': 'integer'}}},
    'std_msgs/String': {'type': 'object', 'properties': {'data': {'type': 'string'}}},
    'twolink.JointState': {'type': 'object', 'properties': {
        'stamp_ns': {'type': 'integer'}, 'name': {'type': 'array'},
        'position': {'type': 'array'}, 'velocity': {'type': 'array'},
        'effort': {'type': 'array'}}},
    'twolink.Float64': {'type': 'object', 'properties': {'data': {'type': 'number'}}},
    'twolink.ControllerTerms': {'type': 'object'},
}


def stamp(ns: int) -> dict:
    return {'sec': ns // 1_000_000_000, 'nsec': ns % 1_000_000_000}


def frame_transforms(arm, stamp_ns: int, q1: float, q2: float) -> dict:
    """The arm's frames at (q1, q2) as a foxglove.FrameTransforms message (dict)."""
    return {'transforms': [
        {'timestamp': stamp(stamp_ns), 'parent_frame_id': parent, 'child_frame_id': child,
         'translation': dict(zip('xyz', xyz)), 'rotation': dict(zip('xyzw', quat))}
        for parent, child, xyz, quat in joint_transforms(arm, q1, q2)]}


def scene_update(arm, stamp_ns: int) -> dict:
    """The two links as boxes in their own frames (a foxglove.SceneUpdate, dict)."""
    entities = []
    for frame, length, color in (('link1', arm.link1_length_m, (0.2, 0.5, 0.9, 1.0)),
                                 ('link2', arm.link2_length_m, (0.9, 0.5, 0.2, 1.0))):
        entities.append({
            'timestamp': stamp(stamp_ns), 'frame_id': frame, 'id': frame,
            'lifetime': {'sec': 0, 'nsec': 0}, 'frame_locked': True, 'metadata': [],
            'cubes': [{'pose': {'position': {'x': length / 2.0, 'y': 0.0, 'z': 0.0},
                                'orientation': {'x': 0.0, 'y': 0.0, 'z': 0.0, 'w': 1.0}},
                       'size': {'x': length, 'y': arm.link_width_m,
                                'z': arm.link_thickness_m},
                       'color': dict(zip('rgba', color))}]})
    return {'deletions': [], 'entities': entities}


#: the push arrow's length per newton of force [m/N]
ARROW_M_PER_N = 0.05


def tip_wrench_arrow(arm, stamp_ns: int, q1: float, q2: float, fx_n: float,
                     fy_n: float) -> dict:
    """A push at the tip as a foxglove.SceneUpdate (dict): an arrow in base_link along
    the force, its head at the tip, :data:`ARROW_M_PER_N` long per newton; no force: the
    arrow deleted."""
    size = math.hypot(fx_n, fy_n)
    if size == 0.0:
        return {'deletions': [{'timestamp': stamp(stamp_ns), 'type': 0, 'id': 'tip_wrench'}],
                'entities': []}
    x, y = (float(v) for v in forward(q1, q2, arm.link1_length_m, arm.link2_length_m))
    length = ARROW_M_PER_N * size
    angle = math.atan2(fy_n, fx_n)
    start = (x - length * fx_n / size, y - length * fy_n / size)
    return {'deletions': [], 'entities': [{
        'timestamp': stamp(stamp_ns), 'frame_id': 'base_link', 'id': 'tip_wrench',
        'lifetime': {'sec': 0, 'nsec': 0}, 'frame_locked': False,
        'metadata': [{'key': 'force_n', 'value': f'{fx_n:g}, {fy_n:g}'}],
        'arrows': [{'pose': {'position': {'x': start[0], 'y': start[1], 'z': 0.0},
                             'orientation': {'x': 0.0, 'y': 0.0, 'z': math.sin(angle / 2.0),
                                             'w': math.cos(angle / 2.0)}},
                    'shaft_length': 0.8 * length, 'shaft_diameter': 0.006,
                    'head_length': 0.2 * length, 'head_diameter': 0.015,
                    'color': {'r': 0.9, 'g': 0.1, 'b': 0.1, 'a': 1.0}}]}]}


class LiveView:
    """A Foxglove WebSocket server fed from a :class:`GraphSession`'s probe."""

    def __init__(self, session, robot, port: int = 8765, host: str = '127.0.0.1',
                 rate_hz: float = 50.0) -> None:
        import foxglove
        if not (math.isfinite(rate_hz) and 0.0 < rate_hz <= 1000.0):
            raise StartupError(f'--foxglove-rate must be within (0, 1000] Hz, got {rate_hz}')
        self.robot = robot
        self.period_ns = int(round(1e9 / rate_hz))
        self.context = foxglove.Context()
        try:
            self.server = foxglove.start_server(name='twolink', host=host, port=port,
                                                context=self.context)
        except Exception as err:          # the SDK raises its own RuntimeError subclasses
            raise StartupError(f'--foxglove: cannot serve on {host}:{port} ({err})') from None
        self.port = self.server.port
        self._channels: dict[str, object] = {}
        self._last_slot: dict[str, int] = {}
        self._urdf = urdf_text(robot)
        self._last_scene_ns = -10**18
        from rcl_interfaces.msg import Log
        from rclpy.qos import QoSProfile
        from rclpy.qos import ReliabilityPolicy
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64
        from std_msgs.msg import Float64MultiArray
        # best effort: the loop's reliable writers then never hold a sample back for the
        # view. Decimated at the source (before, the view took the 1 kHz streams and kept
        # one sample a period: the loop's writers still sent every sample to this
        # process, and the pace fell by 10-44 %); /rosout, slow, newest only
        feed = QoSProfile(depth=FEED_DEPTH, reliability=ReliabilityPolicy.BEST_EFFORT)
        probe = session.probe

        def follow(msg_type, relative: str, handler) -> None:
            topic = session.topic(relative)
            probe.create_subscription(msg_type, session.topic(interfaces.live_topic(relative)),
                                      lambda raw, t=topic: handler(t, raw), feed, raw=True)
        for relative in (interfaces.JOINT_STATES, interfaces.REFERENCE):
            follow(JointState, relative, self._on_joint_state)
        for relative in interfaces.PWM:
            follow(Float64, relative, self._on_float)
        self._terms_topic = session.topic(interfaces.CONTROLLER_TERMS)
        follow(Float64MultiArray, interfaces.CONTROLLER_TERMS, lambda _t, raw: self._on_terms(raw))
        probe.create_subscription(
            Log, '/rosout', self._on_log,
            QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
        from geometry_msgs.msg import WrenchStamped
        from rclpy.qos import DurabilityPolicy
        self._push = (0.0, 0.0)
        self._push_drawn = (0.0, 0.0)
        probe.create_subscription(       # latched, a message when it changes
            WrenchStamped, session.topic(interfaces.PLANT_TIP_WRENCH), self._on_push,
            QoSProfile(depth=10, durability=DurabilityPolicy.TRANSIENT_LOCAL))
        self._clock_ns = 0
        # advertise every channel now, so the app lists them before the first message
        for topic, schema in (('/tf', 'foxglove.FrameTransforms'),
                              ('/scene', 'foxglove.SceneUpdate'),
                              ('/robot_description', 'std_msgs/String'),
                              ('/log', 'foxglove.Log'),
                              (self._terms_topic, 'twolink.ControllerTerms'),
                              *((session.topic(t), 'twolink.JointState')
                                for t in (interfaces.JOINT_STATES, interfaces.REFERENCE)),
                              *((session.topic(t), 'twolink.Float64')
                                for t in interfaces.PWM)):
            self.channel(topic, schema)

    def channel(self, topic: str, schema_name: str):
        """The JSON channel of a topic (made on first use)."""
        ch = self._channels.get(topic)
        if ch is None:
            import foxglove
            schema = foxglove.Schema(name=schema_name, encoding='jsonschema',
                                     data=json.dumps(SCHEMAS[schema_name]).encode())
            ch = self._channels[topic] = foxglove.Channel(topic, schema=schema,
                                                          message_encoding='json',
                                                          context=self.context)
        return ch

    def _due(self, topic: str, stamp_ns: int) -> bool:
        """The first sample of each period of graph time (a fixed grid, so a sample the
        probe missed does not shift the ones after it): what the feed sends already, at
        the view's rate; a check, should a feed be faster."""
        slot = stamp_ns // self.period_ns
        if self._last_slot.get(topic) == slot:
            return False
        self._last_slot[topic] = slot
        return True

    def _log(self, topic: str, schema: str, message: dict, stamp_ns: int) -> None:
        self.channel(topic, schema).log(json.dumps(message).encode(), log_time=max(0, stamp_ns))

    def _on_joint_state(self, topic: str, raw: bytes) -> None:
        try:
            ns = header_stamp_ns(raw)                  # every sample: the view's clock
            if not self._due(topic, ns):
                self._clock_ns = max(self._clock_ns, ns)
                return
            data = decode_joint_state(raw)
        except (ValueError, IndexError):
            return
        self._clock_ns = max(self._clock_ns, ns)
        self._log(topic, 'twolink.JointState', {
            'stamp_ns': ns, 'name': list(data.name), 'position': list(data.position),
            'velocity': list(data.velocity), 'effort': list(data.effort)}, ns)
        if topic.endswith('/' + interfaces.JOINT_STATES) and \
                not topic.endswith('encoder/' + interfaces.JOINT_STATES) and \
                len(data.position) >= 2:
            self._log('/tf', 'foxglove.FrameTransforms',
                      frame_transforms(self.robot.arm, ns, data.position[0],
                                       data.position[1]), ns)
            if self._push != (0.0, 0.0) or self._push_drawn != (0.0, 0.0):
                self._push_drawn = self._push
                self._log('/scene', 'foxglove.SceneUpdate', tip_wrench_arrow(
                    self.robot.arm, ns, data.position[0], data.position[1], *self._push), ns)
            if ns - self._last_scene_ns >= 1_000_000_000 or ns < self._last_scene_ns:
                self._last_scene_ns = ns
                self._log('/scene', 'foxglove.SceneUpdate', scene_update(self.robot.arm, ns),
                          ns)
                self._log('/robot_description', 'std_msgs/String', {'data': self._urdf}, ns)

    def _on_float(self, topic: str, raw: bytes) -> None:
        # no stamp: at the view's clock (the feed sends one a period, which the
        # joint_states of its period may follow rather than precede)
        try:
            self._log(topic, 'twolink.Float64', {'data': decode_float64(raw)},
                      self._clock_ns)
        except (ValueError, IndexError):
            return

    def _on_terms(self, raw: bytes) -> None:
        topic = self._terms_topic
        try:
            data = decode_float64_multiarray(raw)[2]
        except (ValueError, IndexError):
            return
        if len(data) != 2 * len(interfaces.CONTROLLER_TERM_NAMES):
            return
        terms = {name: {'joint1': data[2 * i], 'joint2': data[2 * i + 1]}
                 for i, name in enumerate(interfaces.CONTROLLER_TERM_NAMES)}
        self._log(topic, 'twolink.ControllerTerms', terms, self._clock_ns)

    def _on_push(self, msg) -> None:
        self._push = (float(msg.wrench.force.x), float(msg.wrench.force.y))

    def _on_log(self, msg) -> None:
        ns = msg.stamp.sec * 1_000_000_000 + msg.stamp.nanosec
        self._log('/log', 'foxglove.Log', {'timestamp': stamp(ns),
                                           'level': LOG_LEVELS.get(int(msg.level), 0),
                                           'message': msg.msg, 'name': msg.name,
                                           'file': msg.file, 'line': int(msg.line)},
                  self._clock_ns)

    def close(self) -> None:
        self.server.stop()

