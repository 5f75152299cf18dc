"""Every package is a real ament_python package that ros2 run / ros2 launch can use."""
import configparser
import os
import pathlib

from ament_index_python.packages import get_package_prefix
from ament_index_python.packages import get_package_share_directory
from catkin_pkg.package import parse_package
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGES = sorted(p.name for p in (ROOT / 'src').iterdir() if (p / 'package.xml').exists())
EXECUTABLES = {
    'twolink_plant': ['plant'],
    'twolink_control': ['driver_bridge', 'controller'],
    'twolink_trajectory': ['trajectory_generator'],
    'twolink_bag': ['recorder'],
    'twolink_bringup': ['container'],
}


def test_package_set():
    assert {'twolink_core', 'twolink_plant', 'twolink_control', 'twolink_trajectory',
            'twolink_bringup', 'twolink_cli'} <= set(PACKAGES)
    assert all(name.startswith('twolink_') for name in PACKAGES)


@pytest.mark.parametrize('name', PACKAGES)
def test_package_xml_format_3_ament_python(name):
    pkg = parse_package(str(ROOT / 'src' / name / 'package.xml'))   # validates e-mail etc.
    assert pkg.package_format == 3 and pkg.name == name
    assert pkg.get_build_type() == 'ament_python'
    assert (ROOT / 'src' / name / 'resource' / name).exists()
    assert not (ROOT / 'src' / name / 'test' / 'test_copyright.py').exists()


@pytest.mark.parametrize('name', PACKAGES)
def test_installed_into_ament_index(name):
    prefix = get_package_prefix(name)
    assert os.path.isfile(os.path.join(get_package_share_directory(name), 'package.xml'))
    assert prefix in os.environ['AMENT_PREFIX_PATH']


@pytest.mark.parametrize('name', sorted(EXECUTABLES))
def test_node_executables_resolve_like_ros2_run(name):
    cfg = configparser.ConfigParser()
    cfg.read(ROOT / 'src' / name / 'setup.cfg')
    assert cfg['install']['install_scripts'] == f'$base/lib/{name}'
    for exe in EXECUTABLES[name]:
        path = os.path.join(get_package_prefix(name), 'lib', name, exe)
        assert os.access(path, os.X_OK), path


def test_core_depends_on_no_ros_package():
    pkg = parse_package(str(ROOT / 'src' / 'twolink_core' / 'package.xml'))
    assert not [d.name for d in pkg.exec_depends if not d.name.startswith('python3-')]
