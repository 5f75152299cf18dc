"""ROS parameters declared from the core's configuration objects, validated by them.

Each section (``controller``, ``robot.encoder`` ...) is a core ``Config``. Every leaf is
declared with a descriptor built from its :func:`twolink_core.config.spec` metadata
(description, unit, range, read-only). The on-set callback builds the candidate configs
and refuses the change with the core's error text if that fails; the post-set callback
swaps the new configs in. Nothing is accepted and then ignored.
"""
from __future__ import annotations

from collections.abc import Callable
from collections.abc import Mapping
import math
from typing import Any

from rcl_interfaces.msg import FloatingPointRange
from rcl_interfaces.msg import IntegerRange
from rcl_interfaces.msg import ParameterDescriptor
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter

from twolink_core.config import Config
from twolink_core.config import describe
from twolink_core.config import field_meta
from twolink_core.config import flatten
from twolink_core.errors import ParameterError
from twolink_core.parameter_file import SHARED_EXTRA
from twolink_core.parameter_file import build_sections
from twolink_core.parameter_file import unknown_parameters
from twolink_ros.rclpy_compat import parameter_overrides

_BIG = 1.0e300


def descriptor_for(field, read_only: bool) -> ParameterDescriptor:
    """ParameterDescriptor of one config field: description, range, read-only."""
    meta = field_meta(field)
    desc = ParameterDescriptor(description=describe(field),
                               read_only=read_only or bool(meta.get('read_only')),
                               dynamic_typing=True)
    lo, hi = meta.get('lo'), meta.get('hi')
    hint = field.type if isinstance(field.type, str) else getattr(field.type, '__name__', '')
    if lo is not None or hi is not None:
        constraint = f'range [{lo if lo is not None else "-inf"}, ' \
                     f'{hi if hi is not None else "inf"}]'
        if meta.get('lo_open') or meta.get('hi_open'):
            constraint += ' (open bound strict)'
        desc.additional_constraints = constraint
        if hint == 'int':
            desc.integer_range = [IntegerRange(from_value=int(lo if lo is not None else -2**62),
                                               to_value=int(hi if hi is not None else 2**62),
                                               step=0)]
        elif hint == 'float':
            desc.floating_point_range = [FloatingPointRange(
                from_value=float(lo) if lo is not None else -_BIG,
                to_value=float(hi) if hi is not None else _BIG, step=0.0)]
    if meta.get('choices'):
        desc.additional_constraints = 'one of: ' + ', '.join(meta['choices'])
    return desc


def _ros_value(value: Any) -> Any:
    if isinstance(value, tuple):
        return [float(v) for v in value]
    return value


class ConfigParameters:
    """Declare, validate and live-update a node's config sections.

    ``on_change(configs)`` is called after an accepted change with the new section
    configs. Sections listed in ``read_only`` can only be set at start-up.
    """

    def __init__(self, node: Node, sections: Mapping[str, Config],
                 on_change: Callable[[dict[str, Config]], None] | None = None,
                 read_only: tuple[str, ...] = (), node_kind: str | None = None) -> None:
        self._node = node
        self._sections = dict(sections)
        self._on_change = on_change
        self._names: dict[str, Any] = {}
        for prefix, cfg in self._sections.items():
            ro = any(prefix == p or prefix.startswith(p + '.') for p in read_only)
            for name, (value, field) in flatten(cfg, prefix + '.').items():
                node.declare_parameter(name, _ros_value(value), descriptor_for(field, ro))
                self._names[name] = value
        overrides = parameter_overrides(node)
        if node_kind is not None:
            flat = {name: p.value for name, p in overrides.items()
                    if name not in SHARED_EXTRA}
            bad = unknown_parameters(flat, node_kind)
            if bad:
                raise ParameterError(bad[0], flat[bad[0]], 'unknown parameter')
        self.configs = build_sections(self._sections, self._current())
        node.add_on_set_parameters_callback(self._validate)
        node.add_post_set_parameters_callback(self._apply)

    def _current(self) -> dict[str, Any]:
        out = {}
        for name, default in self._names.items():
            value = _plain(self._node.get_parameter(name).value)
            # an empty list in a parameter file has no type: rcl leaves it unset
            out[name] = () if value is None and isinstance(default, tuple) else value
        return out

    def _candidate(self, params: list[Parameter]) -> dict[str, Config]:
        flat = self._current()
        for p in params:
            if p.name in flat:
                flat[p.name] = _plain(p.value)
        return build_sections(self._sections, flat)

    def _validate(self, params: list[Parameter]) -> SetParametersResult:
        if not any(p.name in self._names for p in params):
            return SetParametersResult(successful=True)
        for p in params:
            if p.name in self._names and p.type_ == Parameter.Type.NOT_SET:
                return SetParametersResult(successful=False,
                                           reason=f'{p.name}: cannot be undeclared')
        try:
            self._candidate(params)
        except ParameterError as err:
            return SetParametersResult(successful=False, reason=str(err))
        return SetParametersResult(successful=True)

    def _apply(self, params: list[Parameter]) -> None:
        if not any(p.name in self._names for p in params):
            return
        self.configs = build_sections(self._sections, self._current())
        changed = ', '.join(f'{p.name}={_plain(p.value)!r}' for p in params)
        self._node.get_logger().info(f'parameters updated: {changed}')
        if self._on_change is not None:
            self._on_change(self.configs)


def _plain(value: Any) -> Any:
    """rclpy parameter values (array.array, numpy) to plain Python."""
    if hasattr(value, 'tolist'):
        value = value.tolist()
    if isinstance(value, list):
        return tuple(value)
    if isinstance(value, float) and math.isnan(value):
        return value
    return value
