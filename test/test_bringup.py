"""The installed launch description and parameter file match the code's single sources."""
import os
import xml.etree.ElementTree as ET

from ament_index_python.packages import get_package_share_directory
import yaml

from twolink_core import interfaces
from twolink_core.parameter_file import default_parameter_file
from twolink_core.parameter_file import load_parameter_file
from twolink_core.parameter_file import load_scenario
from twolink_runner.processes import executable_path

SHARE = get_package_share_directory('twolink_bringup')


def test_parameter_file_equals_the_dataclass_defaults():
    """config/twolink.yaml is what `twolink params` generates: one source of defaults."""
    path = os.path.join(SHARE, 'config', 'twolink.yaml')
    assert load_parameter_file(path) == yaml.safe_load(yaml.safe_dump(default_parameter_file()))
    scenario = load_scenario(load_parameter_file(path))
    assert scenario.controller.mode == 'pid_friction'


def test_launch_xml_starts_every_graph_node_with_the_parameter_file():
    """Composed (the container with every loop node) or isolated (each node's own
    executable), the recorder optional; every node gets the parameter file."""
    root = ET.parse(os.path.join(SHARE, 'launch', 'twolink.launch.xml')).getroot()
    assert root.tag == 'launch'
    args = {a.get('name'): a.get('default') for a in root.findall('arg')}
    assert args['namespace'] == interfaces.DEFAULT_NAMESPACE.strip('/')
    assert args['params_file'].endswith('/config/twolink.yaml')
    assert args['isolated'] == 'false' and args['record'] == 'false'
    composed = [g for g in root.findall('group')
                if g.get('unless') == '$(var isolated)'][0].findall('node')
    assert [(n.get('pkg'), n.get('exec')) for n in composed] == [interfaces.CONTAINER]
    assert composed[0].get('name') is None          # a __node remap would rename them all
    listed = composed[0].get('args').split('--nodes ')[1].split(',')
    assert tuple(listed) == interfaces.LOOP_NODES
    isolated = {(n.get('pkg'), n.get('exec'), n.get('name')) for n in
                [g for g in root.findall('group')
                 if g.get('if') == '$(var isolated)'][0].findall('node')}
    assert isolated == set(interfaces.GRAPH)
    recorder = [n for n in root.findall('node') if n.get('name') == 'recorder'][0]
    assert recorder.get('if') == '$(var record)'
    for node in root.iter('node'):
        assert node.get('namespace') == '$(var namespace)'
        assert any(p.get('from') == '$(var params_file)' for p in node.findall('param'))
        assert os.access(executable_path(node.get('pkg'), node.get('exec')), os.X_OK)
