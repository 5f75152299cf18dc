"""The generated URDF, loaded with yourdfpy, against the core: forward kinematics, masses
and inertias to 1e-12, on parameter sets the test varies; bad input is one line, exit 2."""
import math
import subprocess
import sys

import numpy as np
import pytest
import yourdfpy

from twolink_core.model import kinematics
from twolink_core.model.urdf import urdf_text
from twolink_core.parameter_file import build_scenario

VARIANTS = [
    [],
    ['robot.arm.link1_length_m:=0.41', 'robot.arm.link2_length_m:=0.17',
     'robot.arm.payload_mass_kg:=0.35'],
    ['robot.arm.link_width_m:=0.05', 'robot.arm.link_thickness_m:=0.004',
     'robot.arm.elbow_motor_mass_kg:=0.6', 'robot.arm.link_density_kg_m3:=7850.0'],
]


def load(text, tmp_path):
    path = tmp_path / 'twolink.urdf'
    path.write_text(text)
    return yourdfpy.URDF.load(str(path), load_meshes=False, build_scene_graph=True)


@pytest.mark.parametrize('overrides', VARIANTS)
def test_urdf_matches_the_core(overrides, tmp_path):
    robot = build_scenario(None, overrides).robot
    model = load(urdf_text(robot), tmp_path)
    arm = robot.arm
    rng = np.random.default_rng(len(overrides))
    for q1, q2 in rng.uniform(-math.pi, math.pi, size=(50, 2)):
        model.update_cfg({'joint1': q1, 'joint2': q2})
        tip = model.get_transform('tip', 'base_link')
        elbow = model.get_transform('link2', 'base_link')
        x, y = kinematics.forward(q1, q2, arm.link1_length_m, arm.link2_length_m)
        assert abs(tip[0, 3] - x) < 1e-12 and abs(tip[1, 3] - y) < 1e-12
        assert abs(tip[2, 3]) < 1e-15
        assert abs(elbow[0, 3] - arm.link1_length_m * math.cos(q1)) < 1e-12
        # the tip frame's x axis points along link 2: angle q1 + q2 from the horizontal
        assert abs(math.atan2(tip[1, 0], tip[0, 0]) - math.atan2(math.sin(q1 + q2),
                                                                 math.cos(q1 + q2))) < 1e-12
    for name, link in zip(('link1', 'link2'), arm.links()):
        inertial = model.link_map[name].inertial
        assert abs(inertial.mass - link.mass_kg) < 1e-12
        assert abs(inertial.origin[0, 3] - link.com_m) < 1e-12
        assert abs(inertial.inertia[2, 2] - link.inertia_kg_m2) < 1e-12
        assert np.all(np.linalg.eigvalsh(inertial.inertia) > 0)
    for joint in ('joint1', 'joint2'):
        j = model.joint_map[joint]
        assert list(j.axis) == [0.0, 0.0, 1.0]
        assert j.limit.effort == robot.motor.stall_torque_nm
        assert j.limit.velocity == robot.motor.no_load_speed_rad_s


def test_planar_inertia_is_the_3d_tensors_izz():
    arm = build_scenario(None, VARIANTS[1]).robot.arm
    for body, link in zip(arm.inertia_tensors(), arm.links()):
        assert body.principal_kg_m2[2] == link.inertia_kg_m2
        assert body.mass_kg == link.mass_kg and body.com_m == link.com_m


def test_cli_writes_the_file_and_refuses_bad_parameters(tmp_path):
    out = tmp_path / 'arm.urdf'
    done = subprocess.run([sys.executable, '-m', 'twolink_cli.main', 'urdf', '--out', str(out),
                           '--set', 'robot.arm.payload_mass_kg:=0.1'], capture_output=True,
                          text=True, timeout=60, check=False)
    assert done.returncode == 0, done.stderr
    assert load(out.read_text(), tmp_path).link_map['link2'].inertial.mass > 0
    bad = tmp_path / 'bad.urdf'
    done = subprocess.run([sys.executable, '-m', 'twolink_cli.main', 'urdf', '--out', str(bad),
                           '--set', 'robot.arm.link1_length_m:=-0.2'], capture_output=True,
                          text=True, timeout=60, check=False)
    assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1, done.stderr
    assert 'robot.arm.link1_length_m' in done.stderr and not bad.exists()
