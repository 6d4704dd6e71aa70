"""Node parameters declared once, as fields of the pure config dataclasses (no rclpy).

A config dataclass is the schema of the parameters that fill it: each field carries its
default (the dataclass default), a description and, for numbers, a range, in its metadata::

    @dataclass(frozen=True)
    class LinkLossSettings:
        hold_s: float = field(default=30.0, metadata=param(
            "then hold position this long [s]", name="link_hold_time", min_value=0.0, max_value=3600.0))

:func:`sar_common.ros.params.declare_dataclass` declares every such field on a node and
builds the dataclass from the values; package YAML files hold overrides only. Fields
without ``param`` metadata are not parameters (they are filled by the code).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

PARAM_KEY = "ros_parameter"


@dataclass(frozen=True)
class ParamSpec:
    """What a field declares: its parameter name (the field's name unless given) and descriptor."""

    description: str
    name: str | None = None
    min_value: float | int | None = None
    max_value: float | int | None = None
    choices: tuple[str, ...] | None = None
    read_only: bool = False


def param(description: str, *, name: str | None = None, min_value: float | int | None = None,
          max_value: float | int | None = None, choices: tuple[str, ...] | list[str] | None = None,
          read_only: bool = False) -> dict[str, ParamSpec]:
    """Field metadata that makes a dataclass field a node parameter."""
    if min_value is not None and max_value is not None and min_value > max_value:
        raise ValueError(f"parameter {name or description!r}: min_value {min_value} > max_value {max_value}")
    return {PARAM_KEY: ParamSpec(description, name, min_value, max_value,
                                 tuple(choices) if choices is not None else None, read_only)}


@dataclass(frozen=True)
class ParameterField:
    """One parameter of a config dataclass: the field it fills, its name, default and spec."""

    field_name: str
    name: str
    default: Any
    spec: ParamSpec


def parameter_fields(cls: type, prefix: str = "") -> list[ParameterField]:
    """The parameter fields of a config dataclass, in declaration order (``prefix`` + name)."""
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls!r} is not a dataclass")
    result = []
    for f in dataclasses.fields(cls):
        spec = f.metadata.get(PARAM_KEY)
        if spec is None:
            continue
        if f.default is not dataclasses.MISSING:
            default = f.default
        elif f.default_factory is not dataclasses.MISSING:
            default = f.default_factory()
        else:
            raise TypeError(f"{cls.__name__}.{f.name}: a parameter field needs a default")
        if isinstance(default, tuple):
            default = list(default)  # ROS array parameters are lists
        result.append(ParameterField(f.name, prefix + (spec.name or f.name), default, spec))
    return result


def build(cls: type, values: dict[str, Any], **others: Any) -> Any:
    """The dataclass from parameter values by field name (tuples where the default is one)."""
    kwargs = dict(others)
    for f in dataclasses.fields(cls):
        if f.name in values:
            value = values[f.name]
            kwargs[f.name] = tuple(value) if isinstance(f.default, tuple) and isinstance(value, list) else value
    return cls(**kwargs)


def field_default(cls: type, field_name: str) -> Any:
    """The declared default of one field of a config dataclass (for code that fills it, e.g.
    a mission file's defaults, so that the default lives in one place)."""
    for f in dataclasses.fields(cls):
        if f.name == field_name:
            if f.default is not dataclasses.MISSING:
                return f.default
            if f.default_factory is not dataclasses.MISSING:
                return f.default_factory()
            raise TypeError(f"{cls.__name__}.{field_name} has no default")
    raise KeyError(f"{cls.__name__} has no field {field_name!r}")
