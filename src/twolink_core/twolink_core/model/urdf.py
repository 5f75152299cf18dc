"""The arm as a URDF, generated from the same parameters the plant uses (nothing typed
twice): link lengths, bar cross-section and density, the elbow motor and the payload as
point masses, the joint axes (+z, REP 103), the motors' effort and speed limits.

Frames: ``base_link`` at joint 1 (x horizontal, y up, z toward the viewer), ``link1``
rotating about z at joint 1, ``link2`` at x = l1 of link 1, ``tip`` (fixed) at x = l2 of
link 2. q1 is measured from the horizontal and q2 relative to link 1, as in eq. (1)-(2),
so the URDF's forward kinematics equals :func:`twolink_core.model.kinematics.forward`. Each
link's inertial block is its bar (a box L x w x t) plus its point mass, about the centre
of mass; ``izz`` equals the planar inertia the dynamics use.
"""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET

from twolink_core.model.params import RobotParams

ROBOT_NAME = 'twolink'
LINK_NAMES = ('base_link', 'link1', 'link2', 'tip')


def _fmt(value: float) -> str:
    return repr(float(value))                       # shortest round-trip text


def _xyz(x: float, y: float = 0.0, z: float = 0.0) -> str:
    return f'{_fmt(x)} {_fmt(y)} {_fmt(z)}'


def urdf_text(robot: RobotParams) -> str:
    """The URDF document of ``robot``."""
    arm, motor = robot.arm, robot.motor
    root = ET.Element('robot', name=ROBOT_NAME)
    material = ET.SubElement(root, 'material', name='aluminium')
    ET.SubElement(material, 'color', rgba='0.75 0.77 0.80 1')
    ET.SubElement(root, 'link', name='base_link')
    lengths = (arm.link1_length_m, arm.link2_length_m)
    for i, (body, length) in enumerate(zip(arm.inertia_tensors(), lengths), start=1):
        link = ET.SubElement(root, 'link', name=f'link{i}')
        inertial = ET.SubElement(link, 'inertial')
        ET.SubElement(inertial, 'origin', xyz=_xyz(body.com_m), rpy='0 0 0')
        ET.SubElement(inertial, 'mass', value=_fmt(body.mass_kg))
        ixx, iyy, izz = body.principal_kg_m2
        ET.SubElement(inertial, 'inertia', ixx=_fmt(ixx), ixy='0', ixz='0', iyy=_fmt(iyy),
                      iyz='0', izz=_fmt(izz))
        for tag in ('visual', 'collision'):
            shape = ET.SubElement(link, tag)
            ET.SubElement(shape, 'origin', xyz=_xyz(length / 2.0), rpy='0 0 0')
            geometry = ET.SubElement(shape, 'geometry')
            ET.SubElement(geometry, 'box', size=_xyz(length, arm.link_width_m,
                                                     arm.link_thickness_m))
            if tag == 'visual':
                ET.SubElement(shape, 'material', name='aluminium')
    ET.SubElement(root, 'link', name='tip')
    for i, (parent, child, x) in enumerate((('base_link', 'link1', 0.0),
                                            ('link1', 'link2', arm.link1_length_m)),
                                           start=1):
        joint = ET.SubElement(root, 'joint', name=f'joint{i}', type='continuous')
        ET.SubElement(joint, 'parent', link=parent)
        ET.SubElement(joint, 'child', link=child)
        ET.SubElement(joint, 'origin', xyz=_xyz(x), rpy='0 0 0')
        ET.SubElement(joint, 'axis', xyz='0 0 1')
        # no end stops in the model: continuous; effort and speed are the gearmotor's
        ET.SubElement(joint, 'limit', effort=_fmt(motor.stall_torque_nm),
                      velocity=_fmt(motor.no_load_speed_rad_s))
        ET.SubElement(joint, 'dynamics', damping='0', friction='0')
    tip = ET.SubElement(root, 'joint', name='tip_joint', type='fixed')
    ET.SubElement(tip, 'parent', link='link2')
    ET.SubElement(tip, 'child', link='tip')
    ET.SubElement(tip, 'origin', xyz=_xyz(arm.link2_length_m), rpy='0 0 0')
    ET.indent(root)
    return '<?xml version="1.0"?>\n' + ET.tostring(root, encoding='unicode') + '\n'


def joint_transforms(arm, q1: float, q2: float
                     ) -> list[tuple[str, str, tuple[float, float, float],
                                     tuple[float, float, float, float]]]:
    """The URDF's tree at (q1, q2), as robot_state_publisher would publish it: (parent,
    child, translation, quaternion x y z w) per joint, each joint's origin then its
    rotation about z."""
    def about_z(angle: float) -> tuple[float, float, float, float]:
        return (0.0, 0.0, math.sin(angle / 2.0), math.cos(angle / 2.0))
    return [('base_link', 'link1', (0.0, 0.0, 0.0), about_z(q1)),
            ('link1', 'link2', (arm.link1_length_m, 0.0, 0.0), about_z(q2)),
            ('link2', 'tip', (arm.link2_length_m, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))]
