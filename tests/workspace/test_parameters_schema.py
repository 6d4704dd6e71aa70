"""Parameters declared once from a config dataclass: the fields' defaults, descriptions and
ranges reach the node, YAML/CLI values fill the dataclass, out-of-range values are refused."""
from __future__ import annotations

from dataclasses import dataclass, field

import pytest
import rclpy
from rclpy.parameter import Parameter

from sar_common.parameters import param, parameter_fields
from sar_common.ros.params import ParameterError, declare_dataclass


@dataclass(frozen=True)
class Example:
    speed: float = field(default=2.5, metadata=param("speed [m/s]", min_value=0.0, max_value=10.0))
    hold_s: float = field(default=30.0, metadata=param("hold this long [s]", name="hold_time"))
    mode: str = field(default="hold", metadata=param("what to do", choices=("hold", "home")))
    ids: tuple[str, ...] = field(default=("uav0",), metadata=param("UAV ids"))
    computed: int = 0  # not a parameter


def test_fields_with_param_metadata_are_the_parameters():
    fields = parameter_fields(Example, prefix="link_")
    assert [f.name for f in fields] == ["link_speed", "link_hold_time", "link_mode", "link_ids"]
    assert [f.default for f in fields] == [2.5, 30.0, "hold", ["uav0"]]
    assert fields[0].spec.min_value == 0.0 and fields[0].spec.max_value == 10.0
    with pytest.raises(ValueError):
        param("bad range", min_value=2.0, max_value=1.0)


def test_declare_dataclass_declares_and_builds(context):
    node = rclpy.create_node("schema_test", context=context, parameter_overrides=[
        Parameter("hold_time", Parameter.Type.DOUBLE, 12.0),
        Parameter("ids", Parameter.Type.STRING_ARRAY, ["uav0", "uav1"])])
    try:
        config = declare_dataclass(node, Example, computed=7)
        assert config == Example(speed=2.5, hold_s=12.0, mode="hold", ids=("uav0", "uav1"), computed=7)
        descriptor = node.describe_parameter("speed")
        assert descriptor.description == "speed [m/s]"
        assert descriptor.floating_point_range[0].to_value == 10.0
        assert "one of: hold, home" in node.describe_parameter("mode").additional_constraints
    finally:
        node.destroy_node()


@pytest.mark.parametrize("override, message", [
    (Parameter("speed", Parameter.Type.DOUBLE, 11.0), "speed"),
    (Parameter("mode", Parameter.Type.STRING, "land"), "mode"),
])
def test_declare_dataclass_refuses_bad_values(context, override, message):
    node = rclpy.create_node("schema_test_bad", context=context, parameter_overrides=[override])
    try:
        with pytest.raises(ParameterError, match=message):
            declare_dataclass(node, Example)
    finally:
        node.destroy_node()
