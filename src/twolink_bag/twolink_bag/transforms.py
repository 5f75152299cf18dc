"""/tf and /robot_description for bags: the arm's frames from recorded joint states, as
robot_state_publisher would publish them, serialized with the rosbags type store
(tf2_msgs is not a wheel here). ROS-free: the recorder calls it."""
from __future__ import annotations

from twolink_bag.bagio import TYPESTORE
from twolink_bag.bagio import make_qos
from twolink_core.model.urdf import joint_transforms
from twolink_core.model.urdf import urdf_text
from twolink_core.timing.rates import NS_PER_S
from twolink_core.wire.cdr import CdrError
from twolink_core.wire.cdr import decode_joint_state
from twolink_core.wire.cdr import header_stamp_ns

TF_TOPIC = '/tf'
TF_TYPE = 'tf2_msgs/msg/TFMessage'
DESCRIPTION_TOPIC = '/robot_description'
DESCRIPTION_TYPE = 'std_msgs/msg/String'
_T = TYPESTORE.types


def _stamp(ns: int):
    return _T['builtin_interfaces/msg/Time'](sec=int(ns // NS_PER_S),
                                             nanosec=int(ns % NS_PER_S))


def tf_message_cdr(arm, stamp_ns: int, q1: float, q2: float) -> bytes:
    """A TFMessage with the three joint transforms at (q1, q2), CDR bytes."""
    transforms = []
    for parent, child, (x, y, z), (qx, qy, qz, qw) in joint_transforms(arm, q1, q2):
        header = _T['std_msgs/msg/Header'](stamp=_stamp(stamp_ns), frame_id=parent)
        transform = _T['geometry_msgs/msg/Transform'](
            translation=_T['geometry_msgs/msg/Vector3'](x=x, y=y, z=z),
            rotation=_T['geometry_msgs/msg/Quaternion'](x=qx, y=qy, z=qz, w=qw))
        transforms.append(_T['geometry_msgs/msg/TransformStamped'](
            header=header, child_frame_id=child, transform=transform))
    return bytes(TYPESTORE.serialize_cdr(_T[TF_TYPE](transforms=transforms), TF_TYPE))


class BagTransforms:
    """Adds /tf (decimated to ``rate_hz``) and a latched /robot_description to a
    :class:`~twolink_bag.bagio.BagWriter`, from the joint_states it records."""

    def __init__(self, writer, robot, rate_hz: float, tf: bool = True,
                 description: bool = True) -> None:
        self.writer = writer
        self.robot = robot
        self.period_ns = int(round(NS_PER_S / rate_hz))
        self._next_ns: int | None = None
        self._tf = tf
        if tf:
            writer.add_topic(TF_TOPIC, TF_TYPE, [make_qos(True, False, 100)])
        if description:
            writer.add_topic(DESCRIPTION_TOPIC, DESCRIPTION_TYPE, [make_qos(True, True, 1)])
        self._described = not description
        self.written = 0

    def joint_states(self, log_ns: int, raw: bytes) -> None:
        """A recorded joint_states message: write /tf when one is due."""
        if not self._described:
            text = urdf_text(self.robot)
            self.writer.write(DESCRIPTION_TOPIC, log_ns, bytes(TYPESTORE.serialize_cdr(
                _T[DESCRIPTION_TYPE](data=text), DESCRIPTION_TYPE)))
            self._described = True
        if not self._tf:
            return
        stamp = header_stamp_ns(raw)              # cheap; decode only when one is due
        if self._next_ns is not None and stamp < self._next_ns:
            return
        state = decode_joint_state(raw)
        if len(state.position) != 2:
            return
        self._next_ns = state.stamp_ns + self.period_ns
        self.writer.write(TF_TOPIC, log_ns, tf_message_cdr(self.robot.arm, state.stamp_ns,
                                                           *state.position))
        self.written += 1

    def take(self, topic: str, log_ns: int, raw: bytes) -> str | None:
        """:meth:`joint_states`, a bad message answered with the warning to give (the
        recorder's thread and the writer process each give it their own way), else None."""
        try:
            self.joint_states(log_ns, raw)
        except (CdrError, ValueError) as err:
            return f'{topic}: no /tf for a bad message ({err})'
        return None
