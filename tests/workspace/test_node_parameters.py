"""Every node parameter is declared once, as a field of the node's config dataclasses.

For each node class in NODES the node is created in-process (its own context and domain)
and its declared parameters are compared with the fields of its ``parameter_schemas``:
no parameter outside them, none twice, each with the field's default, description and
range; then the node is created with its package YAML, every key of which must be a
declared parameter that takes the YAML's value.

To add a node: one NodeCase (module, class, package YAMLs, the overrides it needs to start).
"""
from __future__ import annotations

import importlib
import math
import re
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
import rclpy
import yaml
from rclpy.node import Node
from rclpy.parameter import Parameter

from sar_common.parameters import ParameterField, param, parameter_fields
from sar_common.ros.params import ParameterError, declare, declare_dataclass

ROOT = Path(__file__).resolve().parents[2]
NOT_OURS = ("use_sim_time", "start_type_description_service")  # rclpy's own, like qos_overrides.*


@dataclass(frozen=True)
class NodeCase:
    module: str
    cls: str
    node_name: str                                    # its section in the YAMLs
    yamls: tuple[str, ...]                            # under src/, each with the node's section
    overrides: dict[str, Any] = field(default_factory=dict)  # needed to start (not from a schema default)
    namespace: str | None = None

    @property
    def id(self) -> str:
        return self.cls


NODES = [
    NodeCase("mpc_controller.mpc_controller_node", "MpcControllerNode", "mpc_controller",
             ("mpc_controller/config/mpc_controller.yaml",), namespace="/uav0"),
    NodeCase("mpc_controller.simple_controller_node", "SimpleControllerNode", "simple_controller",
             ("mpc_controller/config/simple_controller.yaml",), namespace="/uav0"),
    NodeCase("hedac_planner.hedac_planner_node", "HedacPlanner", "hedac_planner",
             ("hedac_planner/config/hedac_planner.yaml",)),
    NodeCase("hedac_planner.lawnmower_planner_node", "LawnmowerPlanner", "lawnmower_planner",
             ("hedac_planner/config/lawnmower_planner.yaml",)),
    NodeCase("terrain_server.terrain_server_node", "TerrainServer", "terrain_server",
             ("terrain_server/config/terrain_server.yaml",)),
    NodeCase("coverage_tracker.coverage_node", "CoverageNode", "coverage_node",
             ("coverage_tracker/config/coverage_node.yaml",)),
    NodeCase("yolo_detector.detector_node", "DetectorNode", "yolo_detector",
             ("yolo_detector/config/yolo_detector.yaml",), namespace="/uav0"),
    NodeCase("mission_recorder.recorder_node", "McapRecorderNode", "mcap_recorder",
             ("mission_recorder/config/mcap_recorder.yaml",)),
    NodeCase("sar_live_view.live_view_node", "LiveViewNode", "live_view",
             ("sar_live_view/config/live_view.yaml",), overrides={"port": 0}),
    NodeCase("sar_live_view.viz_node", "VizNode", "viz_node", ("sar_live_view/config/viz_node.yaml",)),
    NodeCase("sim_uav.sim_uav_node", "SimUav", "sim_uav", ("sim_uav/config/sim_uav.yaml",)),
    NodeCase("mavlink_bridge.bridge_node", "MavlinkBridge", "mavlink_bridge", ("mavlink_bridge/config/mavlink_bridge.yaml",),
             overrides={"connection_url": "udpin:127.0.0.1:14999"}),
]


def node_class(case: NodeCase) -> type:
    return getattr(importlib.import_module(case.module), case.cls)


def yaml_parameters(path: str, node_name: str) -> dict[str, Any]:
    """The ros__parameters of the node's section (``/**/name``, ``name`` or ``/**``), flattened."""
    document = yaml.safe_load((ROOT / "src" / path).read_text())
    sections = [v for k, v in document.items() if k.split("/")[-1] in (node_name, "**")]
    assert sections, f"{path} has no section for node {node_name}"
    flat: dict[str, Any] = {}

    def walk(prefix: str, value: Any) -> None:
        if isinstance(value, dict):
            for k, v in value.items():
                walk(f"{prefix}{k}.", v)
        else:
            flat[prefix[:-1]] = value

    for section in sections:
        walk("", section["ros__parameters"])
    return flat


def to_parameters(values: dict[str, Any]) -> list[Parameter]:
    return [Parameter(k, value=v) for k, v in values.items()]


def make_node(case: NodeCase, context, overrides: dict[str, Any]):
    kwargs: dict[str, Any] = {"context": context, "parameter_overrides": to_parameters(overrides)}
    if case.namespace:
        kwargs["namespace"] = case.namespace
    return node_class(case)(**kwargs)


def close(node) -> None:
    if callable(getattr(node, "close", None)):  # nodes with worker threads or open files
        node.close()
    node.destroy_node()


def declared_names(node) -> set[str]:
    return {n for n in node._parameters if n not in NOT_OURS and not n.startswith("qos_overrides.")}


def schema_fields(cls: type) -> list[ParameterField]:
    schemas = cls.parameter_schemas
    assert schemas, f"{cls.__name__}.parameter_schemas is empty"
    return [f for schema, prefix in schemas for f in parameter_fields(schema, prefix)]


def same(a: Any, b: Any) -> bool:
    if isinstance(a, (list, tuple)) or isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    if isinstance(a, float) or isinstance(b, float):
        return math.isclose(float(a), float(b), rel_tol=1e-12, abs_tol=0.0)
    return a == b


def descriptor_problems(node, item: ParameterField) -> list[str]:
    """How the declared descriptor of ``item`` differs from its field's spec."""
    d = node.describe_parameter(item.name)
    spec = item.spec
    problems = []
    if d.description != spec.description:
        problems.append(f"{item.name}: description {d.description!r} != {spec.description!r}")
    if d.read_only != spec.read_only:
        problems.append(f"{item.name}: read_only {d.read_only} != {spec.read_only}")
    constraints = "one of: " + ", ".join(spec.choices) if spec.choices else ""
    if d.additional_constraints != constraints:
        problems.append(f"{item.name}: constraints {d.additional_constraints!r} != {constraints!r}")
    ranges = list(d.integer_range) + list(d.floating_point_range)
    if spec.min_value is None and spec.max_value is None:
        if ranges:
            problems.append(f"{item.name}: a range the field does not give")
        return problems
    kind = d.integer_range if isinstance(item.default, int) else d.floating_point_range
    if len(ranges) != 1 or len(kind) != 1:
        return problems + [f"{item.name}: not one range of the default's type {type(item.default).__name__}"]
    low, high = ranges[0].from_value, ranges[0].to_value
    if spec.min_value is not None and not same(low, spec.min_value):
        problems.append(f"{item.name}: min {low} != {spec.min_value}")
    if spec.max_value is not None and not same(high, spec.max_value):
        problems.append(f"{item.name}: max {high} != {spec.max_value}")
    return problems


def schema_problems(node, overridden: Iterable[str] = ()) -> list[str]:
    """Every way the node's declared parameters differ from its ``parameter_schemas``: a
    parameter outside them, a field in two places or not declared, a default (unless
    overridden), description or range that is not the field's."""
    fields = schema_fields(type(node))
    names = [f.name for f in fields]
    problems = [f"{n}: in more than one schema field" for n in sorted({n for n in names if names.count(n) > 1})]
    declared = declared_names(node)
    problems += [f"{n}: declared outside parameter_schemas" for n in sorted(declared - set(names))]
    problems += [f"{n}: a schema field not declared" for n in sorted(set(names) - declared)]
    for item in fields:
        if item.name not in declared:
            continue
        problems += descriptor_problems(node, item)
        value = node.get_parameter(item.name).value
        if item.name not in overridden and not same(value, item.default):
            problems.append(f"{item.name}: {value!r} != the field's default {item.default!r}")
    return problems


@pytest.mark.parametrize("case", NODES, ids=lambda c: c.id)
def test_every_parameter_is_one_schema_field(case: NodeCase, context, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # what a node writes by default (the recorder's MCAP) lands there
    node = make_node(case, context, case.overrides)
    try:
        assert schema_problems(node, case.overrides) == []
    finally:
        close(node)


CASES = {case.cls: case for case in NODES}


@pytest.mark.parametrize("cls, overrides, message", [
    ("MpcControllerNode", {"uav_id": "1uav"}, "parameter 'uav_id': invalid UAV id '1uav'"),
    ("MpcControllerNode", {"formulation": "nlp"}, "solver 'daqp' not available for formulation 'nlp'"),
    ("HedacPlanner", {"uav_ids": ["uav0", "uav1"]}, "'uav_presets' has 1 entries for 2 UAV ids"),
    ("HedacPlanner", {"beta": 0.0}, "parameter 'beta' must be finite and > 0"),
    ("LawnmowerPlanner", {"uav_presets": ["no_such_uav"]}, "no_such_uav"),
    ("CoverageNode", {"uav_ids": ["uav0", "uav0"]}, "non-empty list of distinct ids"),
    ("DetectorNode", {"min_overlap": 512}, "'min_overlap' (512) must be smaller than 'tile_size' (512)"),
    ("VizNode", {"uav_ids": ["uav 0"]}, "invalid UAV id 'uav 0'"),
], ids=lambda v: v if isinstance(v, str) and v in CASES else None)
def test_cross_parameter_checks_refuse_clearly(cls, overrides, message, context, tmp_path, monkeypatch):
    """The checks that moved into the config dataclasses' __post_init__ stop the node with a
    ParameterError (what run_node reports as a bad parameter)."""
    monkeypatch.chdir(tmp_path)
    case = CASES[cls]
    with pytest.raises(ParameterError, match=re.escape(message)):
        make_node(case, context, {**case.overrides, **overrides})


@dataclass(frozen=True)
class _Schema:
    speed: float = field(default=2.0, metadata=param("speed [m/s]", min_value=0.0, max_value=10.0))
    mode: str = field(default="a", metadata=param("mode", choices=("a", "b")))


class _HandDeclaredNode(Node):
    """Declares its schema, then by hand: a parameter outside it, a field again under another
    name and one with a wrong description, default and range."""

    parameter_schemas = ((_Schema, ""), (_Schema, "again_"))

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("hand_declared", **kwargs)
        declare_dataclass(self, _Schema)
        declare(self, "extra", 1, "not in a schema")
        declare(self, "again_speed", 3.0, "speed", min_value=0.0, max_value=20.0)


def test_the_check_finds_hand_declared_parameters(context):
    node = _HandDeclaredNode(context=context)
    try:
        problems = "\n".join(schema_problems(node))
    finally:
        node.destroy_node()
    assert "extra: declared outside parameter_schemas" in problems
    assert "again_mode: a schema field not declared" in problems
    assert "again_speed: description 'speed' != 'speed [m/s]'" in problems
    assert "again_speed: max 20.0 != 10.0" in problems
    assert "again_speed: 3.0 != the field's default 2.0" in problems
    assert "speed:" not in problems.replace("again_speed:", "")


def test_runtime_defaults_replace_the_fields(context):
    node = rclpy.create_node("runtime_defaults", context=context)
    try:
        config = declare_dataclass(node, _Schema, defaults={"speed": 4.0})
        assert config.speed == 4.0 and node.get_parameter("speed").value == 4.0
        with pytest.raises(TypeError, match="no_such"):
            declare_dataclass(node, _Schema, prefix="other_", defaults={"no_such": 1})
    finally:
        node.destroy_node()


@pytest.mark.parametrize("case", NODES, ids=lambda c: c.id)
def test_package_yaml_keys_are_declared_parameters(case: NodeCase, context, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    values: dict[str, Any] = {}
    for path in case.yamls:
        values.update(yaml_parameters(path, case.node_name))
    assert values, f"{case.yamls}: no parameters"
    values.pop("use_sim_time", None)  # rclpy's own; the nodes run on /clock
    node = make_node(case, context, {**values, **case.overrides})
    try:
        unknown = sorted(set(values) - declared_names(node))
        assert not unknown, f"{case.yamls}: keys the node does not declare: {unknown}"
        for key, value in values.items():
            if key not in case.overrides:
                assert same(node.get_parameter(key).value, value), key
    finally:
        close(node)
