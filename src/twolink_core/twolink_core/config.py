"""Validated, frozen configuration objects and their dictionary/YAML round trip.

Every configuration value in twolink is a field of a frozen dataclass declared with
:func:`spec`, which records the default, the allowed range, the unit and a one-line
description. That metadata is the single source of truth: the dataclass validates itself
with it, and the ROS nodes build their ``ParameterDescriptor`` (description, range) from it.
"""
from __future__ import annotations

from collections.abc import Mapping
import dataclasses
import math
import types
import typing
from typing import Any
from typing import TypeVar

from twolink_core.errors import ParameterError

T = TypeVar('T', bound='Config')

_META = 'twolink'


def spec(default: Any, doc: str, *, lo: float | None = None, hi: float | None = None,
         lo_open: bool = False, hi_open: bool = False, unit: str = '',
         choices: tuple[str, ...] | None = None, read_only: bool = False) -> Any:
    """Declare a configuration field: default, description, unit and allowed range."""
    meta = {'doc': doc, 'lo': lo, 'hi': hi, 'lo_open': lo_open, 'hi_open': hi_open,
            'unit': unit, 'choices': choices, 'read_only': read_only}
    if isinstance(default, (list, dict)) or dataclasses.is_dataclass(default):
        return dataclasses.field(default_factory=lambda: default, metadata={_META: meta})
    return dataclasses.field(default=default, metadata={_META: meta})


def field_meta(f: dataclasses.Field) -> dict[str, Any]:
    """Return the :func:`spec` metadata of a field (empty for plain fields)."""
    return dict(f.metadata.get(_META, {}))


def describe(f: dataclasses.Field) -> str:
    """One-line description of a field with its unit and range, for docs and descriptors."""
    meta = field_meta(f)
    text = meta.get('doc', f.name)
    if meta.get('unit'):
        text += f' [{meta["unit"]}]'
    if meta.get('choices'):
        text += ' (one of: ' + ', '.join(meta['choices']) + ')'
    return text


def _check_number(name: str, value: Any, meta: Mapping[str, Any]) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(name, value, 'must be a number')
    value = float(value)
    if not math.isfinite(value):
        raise ParameterError(name, value, 'must be finite')
    lo, hi = meta.get('lo'), meta.get('hi')
    if lo is not None:
        if meta.get('lo_open') and not value > lo:
            raise ParameterError(name, value, f'must be > {lo}')
        if not meta.get('lo_open') and not value >= lo:
            raise ParameterError(name, value, f'must be >= {lo}')
    if hi is not None:
        if meta.get('hi_open') and not value < hi:
            raise ParameterError(name, value, f'must be < {hi}')
        if not meta.get('hi_open') and not value <= hi:
            raise ParameterError(name, value, f'must be <= {hi}')
    return value


class Config:
    """Base class of every frozen configuration dataclass.

    Subclasses are ``@dataclasses.dataclass(frozen=True)`` with fields declared by
    :func:`spec`. Construction validates every field and raises :class:`ParameterError`
    naming the field and the value; :meth:`validate` adds cross-field checks.
    """

    _prefix: str = ''

    def __post_init__(self) -> None:
        hints = typing.get_type_hints(type(self))
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            value = getattr(self, f.name)
            name = self._prefix + f.name
            meta = field_meta(f)
            hint = hints.get(f.name)
            if hint is float:
                object.__setattr__(self, f.name, _check_number(name, value, meta))
            elif hint is int:
                if isinstance(value, bool) or not isinstance(value, int):
                    if isinstance(value, float) and value.is_integer():
                        value = int(value)
                    else:
                        raise ParameterError(name, value, 'must be an integer')
                _check_number(name, value, meta)
                object.__setattr__(self, f.name, value)
            elif hint is bool:
                if not isinstance(value, bool):
                    raise ParameterError(name, value, 'must be true or false')
            elif hint is str:
                if not isinstance(value, str):
                    raise ParameterError(name, value, 'must be a string')
                if meta.get('choices') and value not in meta['choices']:
                    raise ParameterError(name, value,
                                         'must be one of ' + ', '.join(meta['choices']))
        self.validate()

    def validate(self) -> None:
        """Cross-field checks; override in subclasses."""

    def replace(self: T, **changes: Any) -> T:
        """Return a validated copy with some fields changed."""
        return dataclasses.replace(self, **changes)  # type: ignore[type-var]

    # -- dictionary round trip -------------------------------------------------------
    @classmethod
    def from_dict(cls: type[T], data: Mapping[str, Any] | None, path: str = '') -> T:
        """Build from a nested mapping; unknown keys and wrong types name the field."""
        data = dict(data or {})
        hints = {k: _optional_inner(v) for k, v in typing.get_type_hints(cls).items()}
        kwargs: dict[str, Any] = {}
        names = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
        for key in data:
            if key not in names:
                raise ParameterError(path + str(key), data[key], 'unknown parameter')
        for f in dataclasses.fields(cls):  # type: ignore[arg-type]
            if f.name not in data:
                continue
            value = data[f.name]
            hint = hints[f.name]
            if value is None and f.default is None:
                pass
            elif isinstance(hint, type) and issubclass(hint, Config):
                if not isinstance(value, Mapping):
                    raise ParameterError(path + f.name, value, 'must be a mapping')
                value = hint.from_dict(value, path + f.name + '.')
            elif typing.get_origin(hint) is tuple:
                if not isinstance(value, (list, tuple)):
                    raise ParameterError(path + f.name, value, 'must be a list')
                value = tuple(value)
            kwargs[f.name] = value
        try:
            return cls(**kwargs)
        except ParameterError as err:
            if path and not err.field.startswith(path):
                raise ParameterError(path + err.field, err.value, err.reason) from None
            raise

    def to_dict(self) -> dict[str, Any]:
        """Nested plain-Python dictionary (YAML-safe) of every field."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            value = getattr(self, f.name)
            if isinstance(value, Config):
                value = value.to_dict()
            elif isinstance(value, tuple):
                value = list(value)
            out[f.name] = value
        return out

    @classmethod
    def from_yaml(cls: type[T], path: str) -> T:
        """Load from a YAML file holding the nested mapping of :meth:`from_dict`."""
        import yaml

        with open(path, encoding='utf-8') as stream:
            return cls.from_dict(yaml.safe_load(stream) or {})


def _optional_inner(hint: Any) -> Any:
    """``X | None`` -> ``X`` (for nested configs that may be absent)."""
    args = [a for a in typing.get_args(hint) if a is not type(None)]
    if typing.get_origin(hint) in (typing.Union, types.UnionType) and len(args) == 1:
        return args[0]
    return hint


def flatten(cfg: Config, prefix: str = '') -> dict[str, tuple[Any, dataclasses.Field]]:
    """Map dotted names (``arm.link1_length_m``) to (value, field) for every leaf."""
    out: dict[str, tuple[Any, dataclasses.Field]] = {}
    for f in dataclasses.fields(cfg):  # type: ignore[arg-type]
        value = getattr(cfg, f.name)
        if value is None:
            continue                      # an absent optional sub-config
        if isinstance(value, Config):
            out.update(flatten(value, prefix + f.name + '.'))
        else:
            out[prefix + f.name] = (value, f)
    return out


def unflatten(flat: Mapping[str, Any]) -> dict[str, Any]:
    """Inverse of :func:`flatten` for values only: dotted names to a nested mapping."""
    nested: dict[str, Any] = {}
    for dotted, value in flat.items():
        node = nested
        *parents, leaf = dotted.split('.')
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = value
    return nested
