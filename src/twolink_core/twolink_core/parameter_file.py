"""The ROS parameter file (``ros__parameters`` form) as the core's configuration objects.

The default file holds everything under ``/**``: the shared sections (robot, timing,
use_sim_time) and each node's own (plant, controller, trajectory); users may also write
node-specific keys (``/**/controller``). Each node declares exactly the sections listed in
:data:`NODE_SECTIONS`; nested YAML mappings become dotted ROS parameter names
(``robot.arm.link1_length_m``). :func:`default_parameter_file` builds the installed default
file from the dataclass defaults, and a test keeps the two equal, so the defaults live in
one place. :func:`load_scenario` reads a file the way the nodes do, for the offline
simulator and the runner.
"""
from __future__ import annotations

from collections.abc import Mapping
from collections.abc import Sequence
import fnmatch
from typing import Any

import yaml

from twolink_core import interfaces
from twolink_core.config import Config
from twolink_core.config import flatten
from twolink_core.config import unflatten
from twolink_core.control.bench import BenchConfig
from twolink_core.control.controller import ControllerConfig
from twolink_core.control.trajectory import TrajectoryConfig
from twolink_core.device.link import DeviceBackendConfig
from twolink_core.device.loop_setup import check_device_lead
from twolink_core.errors import ParameterError
from twolink_core.model.params import ArmParams
from twolink_core.model.params import DriverParams
from twolink_core.model.params import EncoderParams
from twolink_core.model.params import RobotParams
from twolink_core.sim.simulation import PlantConfig
from twolink_core.sim.simulation import Scenario
from twolink_core.timing.rates import LoopTiming
from twolink_core.wire.recording import RecorderConfig

#: Parameter prefixes and default configs each node declares.
NODE_SECTIONS: dict[str, dict[str, Config]] = {
    interfaces.PLANT_NODE: {'robot': RobotParams(), 'timing': LoopTiming(),
                            'plant': PlantConfig()},
    interfaces.BRIDGE_NODE: {'robot.driver': DriverParams(), 'robot.encoder': EncoderParams(),
                             'timing': LoopTiming(), 'driver': DeviceBackendConfig()},
    interfaces.CONTROLLER_NODE: {'robot': RobotParams(), 'timing': LoopTiming(),
                                 'controller': ControllerConfig()},
    interfaces.TRAJECTORY_NODE: {'robot.arm': ArmParams(), 'timing': LoopTiming(),
                                 'trajectory': TrajectoryConfig()},
    interfaces.RECORDER_NODE: {'recorder': RecorderConfig(), 'robot': RobotParams()},
    interfaces.BENCH_NODE: {'robot.driver': DriverParams(), 'timing': LoopTiming(),
                            'bench': BenchConfig()},
}
#: Sections shared by all nodes, written under ``/**``.
SHARED_SECTIONS = ('robot', 'timing')
#: Top-level parameters of every node besides the sections. No node reads the ROS clock
#: (time comes from the stamps the plant writes), so none subscribes to /clock for it:
#: rclpy's time source adds a /clock subscription to every node with use_sim_time true.
SHARED_EXTRA = {'use_sim_time': False}


def node_key(node: str) -> str:
    """Parameter-file key of a node in any namespace."""
    return f'/**/{node}'


def default_parameter_file() -> dict[str, Any]:
    """The default parameter file as a mapping (what ``config/twolink.yaml`` holds).

    Everything sits under ``/**``: the node sections are disjoint (each node declares only
    its own), and rcl ranks ``-p name:=value`` like a ``/**`` entry, so a node-specific
    key in a file would silently beat a command-line override.
    """
    params: dict[str, Any] = dict(SHARED_EXTRA)
    params['robot'] = RobotParams().to_dict()
    params['timing'] = LoopTiming().to_dict()
    for sections in NODE_SECTIONS.values():
        for prefix, cfg in sections.items():
            if prefix.split('.')[0] not in SHARED_SECTIONS:
                params[prefix] = cfg.to_dict()
    return {'/**': {'ros__parameters': params}}


def dump_parameter_file(data: Mapping[str, Any]) -> str:
    """YAML text of a parameter file, with a header."""
    header = ('# twolink parameter file (ros__parameters form). Generated from the dataclass\n'
              '# defaults in twolink_core (`twolink params`); a test keeps them equal.\n'
              '# Units are SI, angles in radians. Override with --params-file or -p.\n')
    return header + yaml.safe_dump(dict(data), sort_keys=False, default_flow_style=False)


def node_parameters(data: Mapping[str, Any], node: str,
                    namespace: str = interfaces.DEFAULT_NAMESPACE) -> dict[str, Any]:
    """Flat ROS parameters a node named ``node`` in ``namespace`` gets from the file.

    Keys are matched the way rcl matches them: ``/**`` and glob patterns against the
    fully qualified node name; later, more specific sections override earlier ones.
    """
    fqn = (namespace.rstrip('/') + '/' + node) if namespace != '/' else '/' + node
    flat: dict[str, Any] = {}
    if not isinstance(data, Mapping):
        raise ParameterError('parameter file', type(data).__name__, 'must be a mapping')
    for key, section in data.items():
        pattern = str(key) if str(key).startswith('/') else '/' + str(key)
        regex_ok = fnmatch.fnmatchcase(fqn, pattern.replace('/**/', '/*/')) or \
            fnmatch.fnmatchcase(fqn, pattern) or pattern == '/**' or \
            (pattern.startswith('/**/') and fqn.endswith('/' + pattern[4:]))
        if not regex_ok:
            continue
        if not isinstance(section, Mapping) or 'ros__parameters' not in section:
            raise ParameterError(str(key), section, 'needs a ros__parameters mapping')
        params = section['ros__parameters']
        if not isinstance(params, Mapping):
            raise ParameterError(f'{key}.ros__parameters', params, 'must be a mapping')
        flat.update(flatten_plain(params))
    return flat


def flatten_plain(tree: Mapping[str, Any], prefix: str = '') -> dict[str, Any]:
    """A nested YAML mapping as dotted ROS parameter names (``a: {b: 1}`` -> ``a.b``)."""
    out: dict[str, Any] = {}
    for key, value in tree.items():
        if isinstance(value, Mapping):
            out.update(flatten_plain(value, f'{prefix}{key}.'))
        else:
            out[f'{prefix}{key}'] = value
    return out


def build_sections(sections: Mapping[str, Config], flat: Mapping[str, Any]) -> dict[str, Config]:
    """Build each section's config from flat dotted values, defaults filling the gaps;
    with both ``trajectory`` and ``timing``, a lead whose points would overfill the
    device loop's queue is refused (:func:`~twolink_core.device.loop_setup.
    check_device_lead`)."""
    out = {}
    for prefix, default in sections.items():
        values = {name: value for name, (value, _) in flatten(default, prefix + '.').items()}
        values.update({k: v for k, v in flat.items() if k in values})
        tree = unflatten({k[len(prefix) + 1:]: v for k, v in values.items()})
        out[prefix] = type(default).from_dict(tree, prefix + '.')
    if 'trajectory' in out and 'timing' in out:    # the trajectory node's: across sections
        check_device_lead(out['trajectory'].lead_s, out['timing'].trajectory_rate_hz)
    return out


def section_names(sections: Mapping[str, Config]) -> set[str]:
    """Every dotted parameter name of some sections."""
    return {name for prefix, cfg in sections.items() for name in flatten(cfg, prefix + '.')}


def unknown_parameters(flat: Mapping[str, Any], node: str) -> list[str]:
    """Names a node would be given that no twolink node declares in those sections."""
    sections = NODE_SECTIONS[node]
    known = section_names(sections) | set(SHARED_EXTRA)
    all_roots = {p.split('.')[0] for secs in NODE_SECTIONS.values() for p in secs}
    bad = []
    for name in flat:
        if name in known:
            continue
        mine = any(name.startswith(prefix + '.') for prefix in sections)
        if mine or name.split('.')[0] not in all_roots:
            bad.append(name)
    return bad


def node_configs(flat: Mapping[str, Any], node: str,
                 strict: bool = True) -> dict[str, Config]:
    """Build a node's section configs from flat parameters; unknown names are errors."""
    out = build_sections(NODE_SECTIONS[node], flat)
    if strict:
        for name in unknown_parameters(flat, node):
            raise ParameterError(name, flat[name], 'unknown parameter')
    return out


def load_parameter_file(path: str) -> dict[str, Any]:
    """Read and minimally check a parameter file."""
    try:
        with open(path, encoding='utf-8') as stream:
            data = yaml.safe_load(stream)
    except yaml.YAMLError as err:
        raise ParameterError('parameter file', path, f'not valid YAML: {err}') from None
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise ParameterError('parameter file', path, 'must hold a mapping of node sections')
    return dict(data)


def load_scenario(data: Mapping[str, Any] | None = None, duration_s: float = 3.0,
                  namespace: str = interfaces.DEFAULT_NAMESPACE) -> Scenario:
    """The :class:`Scenario` the graph would run with this parameter file."""
    data = default_parameter_file() if data is None else data
    plant = node_configs(node_parameters(data, interfaces.PLANT_NODE, namespace),
                         interfaces.PLANT_NODE)
    control = node_configs(node_parameters(data, interfaces.CONTROLLER_NODE, namespace),
                           interfaces.CONTROLLER_NODE)
    traj = node_configs(node_parameters(data, interfaces.TRAJECTORY_NODE, namespace),
                        interfaces.TRAJECTORY_NODE)
    bridge = node_configs(node_parameters(data, interfaces.BRIDGE_NODE, namespace),
                          interfaces.BRIDGE_NODE)
    robot = plant['robot']
    if bridge['robot.encoder'] != robot.encoder or bridge['robot.driver'] != robot.driver:
        robot = robot.replace(encoder=bridge['robot.encoder'], driver=bridge['robot.driver'])
    timings = {plant['timing'], control['timing'], traj['timing'], bridge['timing']}
    if len(timings) != 1:
        raise ParameterError('timing', sorted(str(t) for t in timings),
                             'must be the same for every node (set it under /**)')
    return Scenario(robot=robot, plant=plant['plant'], controller=control['controller'],
                    trajectory=traj['trajectory'], timing=plant['timing'],
                    duration_s=duration_s, controller_model=control['robot'])


def parse_override(item: str) -> tuple[str, Any]:
    """``NAME:=VALUE`` (what ``-p`` and ``--set`` take) -> (name, value read as YAML, the
    way rcl reads it). Raises :class:`ParameterError` naming the problem."""
    name, sep, text = str(item).partition(':=')
    if not sep or not name:
        raise ParameterError('override', item, 'takes NAME:=VALUE')
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError:
        raise ParameterError(name, text, 'value is not valid YAML') from None
    return name, tuple(value) if isinstance(value, list) else value


def known_parameters() -> set[str]:
    """Every parameter name some twolink node declares."""
    return set().union(*(section_names(s) for s in NODE_SECTIONS.values())) | set(SHARED_EXTRA)


def with_overrides(data: Mapping[str, Any] | None,
                   overrides: Sequence[str] = ()) -> dict[str, Any]:
    """A parameter file (default: the installed defaults) with ``NAME:=VALUE`` overrides
    applied under ``/**``, as ``-p`` applies them to every node; unknown names refused."""
    data = dict(default_parameter_file() if data is None else data)
    if not overrides:
        return data
    shared = dict(data.get('/**') or {'ros__parameters': {}})
    flat = dict(flatten_plain(shared.get('ros__parameters') or {}))
    known = known_parameters()
    for item in overrides:
        name, value = parse_override(item)
        if name not in known:
            raise ParameterError(name, value, 'unknown parameter (see `twolink params`)')
        flat[name] = list(value) if isinstance(value, tuple) else value
    data['/**'] = {'ros__parameters': unflatten(flat)}
    return data


def build_scenario(params_path: str | None, overrides: Sequence[str] = (),
                   duration_s: float = 3.0) -> Scenario:
    """The scenario the graph runs with this parameter file and these overrides (what
    ``twolink simulate``, the runner and the tests all use)."""
    data = load_parameter_file(params_path) if params_path else None
    return load_scenario(with_overrides(data, overrides), duration_s=duration_s)
