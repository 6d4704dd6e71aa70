"""One source of the flight limits: the scenario. Its minimum height above terrain, raised
here from 35 m to 45 m, reaches every node through /search/area and nothing else: the
controller flies under it, the MAVLink bridge's guard (the same rule, built from the very
message the mission recorded) clamps at it, and the report checks the flight against it.
A real mission over DDS, read back from its MCAP with rosbags (an independent reader)."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from sar_mission.harness import run_mission
from sar_mission.mission_config import default_mission_path, load_mission, scenario_min_height

pytestmark = pytest.mark.slow

RAISED_MIN_HEIGHT = 45.0  # [m] the scenario's, instead of the paper's 35 m
GOAL_HEIGHT = 55.0
MISSION_S = 60.0


def read_topic(mcap: Path, topic: str) -> list:
    from rosbags.highlevel import AnyReader

    with AnyReader([mcap]) as reader:
        connections = [c for c in reader.connections if c.topic == topic]
        return [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages(connections=connections)]


@pytest.fixture(scope="module")
def raised_run(tmp_path_factory, new_ros_domain) -> Path:
    from terrain_server.scenario import default_scenario_path

    base = tmp_path_factory.mktemp("flight_limits")
    scenario = json.loads(Path(default_scenario_path()).read_text())
    assert scenario["properties"]["min_height_above_terrain"] == 35.0
    scenario["properties"]["min_height_above_terrain"] = RAISED_MIN_HEIGHT
    path = base / "raised_scenario.geojson"
    path.write_text(json.dumps(scenario))
    config = load_mission(default_mission_path())
    config.terrain["scenario_path"] = str(path)
    config.end_sim_time, config.end_eta_target = MISSION_S, 1.0
    assert scenario_min_height(config) == RAISED_MIN_HEIGHT
    result = run_mission(config, base / "run", domain_id=new_ros_domain(), progress=False)
    assert result.ok, result.reason
    return base / "run"


def test_the_controller_flies_under_the_scenarios_minimum(raised_run: Path) -> None:
    mcap = raised_run / "mission.mcap"
    (area,) = read_topic(mcap, "/search/area")
    assert area.min_height_above_terrain == RAISED_MIN_HEIGHT
    last = {kv.key: kv.value for kv in read_topic(mcap, "/uav0/controller/status")[-1].values}
    assert last["search_area"] == "yes" and float(last["min_height_above_terrain"]) == RAISED_MIN_HEIGHT
    from sar_common.grid import GridSpec

    (elevation,) = read_topic(mcap, "/terrain/elevation")
    grid = GridSpec(elevation.origin.x, elevation.origin.y, elevation.resolution, elevation.width, elevation.height)
    terrain = np.asarray(elevation.data, dtype=float).reshape(grid.shape)
    xyz = np.array([(m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z)
                    for m in read_topic(mcap, "/uav0/odom")])
    height = xyz[:, 2] - grid.sample_bilinear(terrain, xyz[:, 0], xyz[:, 1])
    climbed = int(np.argmax(height >= RAISED_MIN_HEIGHT))
    assert height[climbed] >= RAISED_MIN_HEIGHT and climbed < len(height) - 100  # it got there, and flew on
    assert height[climbed:].min() >= RAISED_MIN_HEIGHT - 0.05


def test_the_report_checks_against_the_recorded_minimum(raised_run: Path) -> None:
    summary = json.loads((raised_run / "summary.json").read_text())
    heights = summary["uavs"]["uav0"]["height_above_terrain_m"]
    assert heights["limit_min"] == RAISED_MIN_HEIGHT and heights["goal"] == GOAL_HEIGHT
    assert summary["violation_count"] == 0


def test_the_bridge_guard_takes_the_same_limits_from_the_same_message(raised_run: Path) -> None:
    from mavlink_bridge.setpoint_gate import SetpointGate

    from sar_common.presets import uav_limits
    from sar_common.ros.conversions import polygon_from_msg, raster_from_msg, safety_limits_from_msg

    mcap = raised_run / "mission.mcap"
    (area,) = read_topic(mcap, "/search/area")
    (elevation,) = read_topic(mcap, "/terrain/elevation")
    margin = 5.0
    gate = SetpointGate(uav_limits("matrice_210_v2"), margin=margin, horizon_s=0.5)
    gate.set_search_area(polygon_from_msg(area.flight_area), area.max_altitude, area.min_height_above_terrain,
                         tuple(polygon_from_msg(z) for z in area.no_fly_zones))
    gate.set_terrain(*raster_from_msg(elevation))
    controller_rule = safety_limits_from_msg(area, margin)
    assert gate.limits.min_height_above_terrain == controller_rule.min_height_above_terrain == RAISED_MIN_HEIGHT
    assert gate.limits.max_altitude == controller_rule.max_altitude
    np.testing.assert_array_equal(gate.limits.geofence, controller_rule.geofence)
    # at home, 44 m above the ground (1 m under the minimum), a descent is turned into a climb
    ground = float(gate.terrain_height(0.0, 0.0))
    assert math.isfinite(ground)
    result = gate.check([0.0, 0.0, ground + RAISED_MIN_HEIGHT - 1.0], [0.0, 0.0, -2.0], 0.0)
    assert result.forwarded and result.velocity[2] > 0.0 and "min_height" in result.interventions
    # 10 m above the minimum the same descent passes
    result = gate.check([0.0, 0.0, ground + RAISED_MIN_HEIGHT + 10.0], [0.0, 0.0, -2.0], 0.0)
    assert result.forwarded and result.velocity[2] == pytest.approx(-2.0) and not result.interventions
