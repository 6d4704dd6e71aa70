"""Declaring node parameters with descriptors and ranges, and refusing bad values clearly.

Every node declares its parameters through :func:`declare` so that each carries a
description and, for numbers, a range that rclpy enforces at declaration (values from
YAML files and ``--ros-args -p``) and on every later ``set_parameters``.
:func:`declare_dataclass` declares the fields of a pure config dataclass that carry
:func:`sar_common.parameters.param` metadata: the parameter's one declaration.
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import InvalidParameterValueException
from rclpy.node import Node

from sar_common.parameters import build, parameter_fields


class ParameterError(ValueError):
    """A parameter value the node cannot run with; the message says which and why."""


def declare(
    node: Node,
    name: str,
    default: Any,
    description: str,
    *,
    min_value: float | int | None = None,
    max_value: float | int | None = None,
    read_only: bool = False,
    choices: list[str] | None = None,
) -> Any:
    """Declare a parameter with a descriptor and return its (validated) value."""
    descriptor = ParameterDescriptor(description=description, read_only=read_only)
    if choices:
        descriptor.additional_constraints = "one of: " + ", ".join(choices)
    if min_value is not None or max_value is not None:
        if isinstance(default, bool):
            raise TypeError(f"range given for boolean parameter {name}")
        if isinstance(default, int):
            descriptor.integer_range = [
                IntegerRange(
                    from_value=int(min_value if min_value is not None else -(2**63)),
                    to_value=int(max_value if max_value is not None else 2**63 - 1),
                    step=0,
                )
            ]
        else:
            descriptor.floating_point_range = [
                FloatingPointRange(
                    from_value=float(min_value if min_value is not None else -1e308),
                    to_value=float(max_value if max_value is not None else 1e308),
                    step=0.0,
                )
            ]
    try:
        value = node.declare_parameter(name, default, descriptor).value
    except InvalidParameterValueException as exc:
        raise ParameterError(f"parameter '{name}': {exc}") from exc
    if choices and value not in choices:
        raise ParameterError(f"parameter '{name}' = {value!r} is not one of {choices}")
    return value


def declare_dataclass(node: Node, cls: type, prefix: str = "", *, defaults: Mapping[str, Any] | None = None,
                      **others: Any) -> Any:
    """Declare every parameter field of the config dataclass ``cls`` (its default, description
    and range from the field, :mod:`sar_common.parameters`) and return the dataclass built
    from the values; ``others`` fill its fields that are not parameters. ``defaults`` (by field
    name) replaces a field's default where it is known only at run time (the node's namespace,
    a preset's value)."""
    defaults = dict(defaults or {})
    values = {}
    for item in parameter_fields(cls, prefix):
        spec = item.spec
        default = defaults.pop(item.field_name, item.default)
        values[item.field_name] = declare(node, item.name, default, spec.description,
                                          min_value=spec.min_value, max_value=spec.max_value,
                                          read_only=spec.read_only,
                                          choices=list(spec.choices) if spec.choices else None)
    if defaults:
        raise TypeError(f"{cls.__name__} has no parameter fields {sorted(defaults)}")
    try:
        return build(cls, values, **others)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"{cls.__name__}: {exc}") from exc
