"""Every parameter a node lets a user change while it runs is accepted and reaches the
core object it configures; every read-only one is refused. In-process: the nodes are
built in this test's own rclpy context from the installed parameter file."""
import math

import pytest
import rclpy
from rclpy.parameter import Parameter

from twolink_core.config import field_meta
from twolink_core.config import flatten

pytestmark = pytest.mark.ros


@pytest.fixture
def ros(domain_id):
    from twolink_runner.processes import default_params_file
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id,
               args=['--ros-args', '--params-file', default_params_file()])
    yield context
    rclpy.try_shutdown(context=context)


def build_node(context, node_name, cli_args=None):
    """A twolink node of ``node_name`` created in ``context`` (the classes take no
    arguments: they are executables first), with optional node-local ROS arguments."""
    from twolink_bringup.container import node_class
    original_init = rclpy.node.Node.__init__

    def in_context(self, name, **kwargs):
        kwargs.setdefault('context', context)
        if cli_args:
            kwargs.setdefault('cli_args', cli_args)
        original_init(self, name, **kwargs)
    rclpy.node.Node.__init__ = in_context
    try:
        return node_class(node_name)()
    finally:
        rclpy.node.Node.__init__ = original_init


def changed_value(value, field):
    """A valid value different from ``value`` for this field (the first try)."""
    meta = field_meta(field)
    if field.name == 'model_base_parameters':         # six numbers of an arm, or none
        from twolink_core.model.dynamics import plant_row
        from twolink_core.model.params import RobotParams
        return tuple(1.05 * x for x in plant_row(RobotParams())[:6]) if not value else ()
    if meta.get('choices'):
        return next(c for c in meta['choices'] if c != value)
    if isinstance(value, bool):
        return not value
    if isinstance(value, int):
        hi = meta.get('hi')
        return value + 1 if hi is None or value + 1 <= hi else value - 1
    if isinstance(value, float):
        candidate = value * 1.05 if value != 0.0 else 0.01
        hi = meta.get('hi')
        if hi is not None and candidate > hi:
            candidate = value * 0.95
        return candidate
    raise AssertionError(f'{field.name}: no rule for {value!r}')


def core_values(node, section):
    """What the node's core object now holds for ``section`` (flat name -> value)."""
    if section == 'controller':
        cfg = node.controller.config
        for j, pid in enumerate(node.controller._pids):
            assert pid.gains == cfg.gains(j)       # the PID objects got the gains too
    elif section == 'trajectory':
        cfg = node.trajectory.config
    elif section == 'bench':
        cfg = node._params.configs['bench']           # what every sample's PWM reads
    else:
        raise AssertionError(section)
    return {name: value for name, (value, _) in flatten(cfg, section + '.').items()}


@pytest.mark.parametrize('node_name', ['controller', 'trajectory_generator', 'pwm_sweep'])
def test_every_runtime_parameter_is_accepted_and_takes_effect(ros, node_name):
    from twolink_core.parameter_file import NODE_SECTIONS
    node = build_node(ros, node_name)
    try:
        section = {'controller': 'controller', 'trajectory_generator': 'trajectory',
                   'pwm_sweep': 'bench'}[node_name]
        default = NODE_SECTIONS[node_name][section]
        tried = 0
        from twolink_core.config import field_meta
        for name, (_, field) in flatten(default, section + '.').items():
            current = node.get_parameter(name).value
            if field_meta(field).get('read_only'):          # a start-up choice
                result = node.set_parameters([Parameter(name, value=current)])[0]
                assert not result.successful and 'read-only' in result.reason, name
                continue
            current = tuple(current) if isinstance(current, list) else current
            if current is None and isinstance(field.default, tuple):
                current = ()                  # an empty list in the file is left unset
            new = changed_value(current, field)
            result = node.set_parameters([Parameter(name, value=new)])[0]
            if not result.successful and isinstance(new, float):
                new = current * 0.95 if current != 0.0 else -0.01   # a coupled limit
                result = node.set_parameters([Parameter(name, value=new)])[0]
            assert result.successful, (name, new, result.reason)
            held = core_values(node, section)[name]
            assert held == new or (isinstance(new, float) and math.isclose(held, new)), \
                (name, new, held)
            assert node.set_parameters([Parameter(name, value=current)])[0].successful
            tried += 1
        assert tried >= min(10, len(flatten(default, section + '.')))
        for read_only in ('timing.control_rate_hz', 'robot.arm.link1_length_m'):
            if node.has_parameter(read_only):
                result = node.set_parameters([Parameter(read_only, value=123.0)])[0]
                assert not result.successful and 'read-only' in result.reason
    finally:
        node.destroy_node()


@pytest.mark.parametrize('node_name', ['plant', 'driver_bridge', 'controller',
                                       'trajectory_generator', 'recorder', 'pwm_sweep'])
def test_no_node_overwrites_an_attribute_of_rclpy_node(ros, node_name, tmp_path):
    """A node attribute named like one of rclpy's own (the trajectory node once set
    ``self._clock``, breaking every parameter change) is replaced silently: none may."""
    from rclpy.node import Node
    plain = Node('plain', context=ros)
    node = build_node(ros, node_name,
                      ['--ros-args', '-p', f'recorder.output:={tmp_path / "bag"}'])
    try:
        clashes = [name for name, value in vars(plain).items()
                   if type(vars(node).get(name)) is not type(value)]
        assert not clashes, clashes
    finally:
        node.destroy_node()
        plain.destroy_node()
