"""Declaring node parameters with descriptors and ranges, and refusing bad values clearly.

Every node declares its parameters through :func:`declare` so that each carries a
description and, for numbers, a range that rclpy enforces at declaration (values from
YAML files and ``--ros-args -p``) and on every later ``set_parameters``.
"""
from __future__ import annotations

from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import InvalidParameterValueException
from rclpy.node import Node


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
