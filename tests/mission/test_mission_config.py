"""Mission YAML validation: what the harness and the launch file accept or refuse."""
from __future__ import annotations

import copy

import pytest
import yaml

from sar_mission.mission_config import (
    MissionConfigError,
    default_mission_path,
    load_mission,
    node_parameters,
    parse_mission,
    scenario_min_height,
)


@pytest.fixture()
def default_data() -> dict:
    with open(default_mission_path(), encoding="utf-8") as handle:
        return yaml.safe_load(handle)


def test_default_mission_is_the_papers_flight_1(default_data: dict) -> None:
    config = parse_mission(default_data)
    assert config.planner == "hedac" and config.controller == "mpc"
    (uav,) = config.uavs
    assert (uav.preset, uav.camera, uav.goal_height) == ("matrice_210_v2", "zenmuse_x5s", 55.0)
    assert scenario_min_height(config) == 35.0  # the scenario's, for every node (Table 4's 35 m)
    # endurance of the Matrice preset caps the simulated time
    assert config.end_time() == min(config.end_sim_time, 1500.0)


@pytest.mark.parametrize(
    "path, value, message",
    [
        (("mission", "planner"), "astar", "mission.planner"),
        (("mission", "controller"), "pid", "mission.controller"),
        (("mission", "dt"), 0.5, "below 10 Hz"),
        (("mission", "dt"), -0.1, "positive"),
        (("mission", "planning_period"), 0.25, "multiple of dt"),
        (("mission", "planning_period"), 0.3, r"multiple of nodes.sim_uav.pose_period \(0.5\)"),  # epochs are poses
        (("nodes", "sim_uav", "pose_period"), 0.4, r"multiple of nodes.sim_uav.pose_period \(0.4\)"),
        (("mission", "end", "eta_target"), 1.5, "eta_target"),
        (("mission", "end", "sim_time"), float("nan"), "sim_time"),
    ],
)
def test_out_of_range_values_are_refused(default_data: dict, path, value, message: str) -> None:
    data = copy.deepcopy(default_data)
    target = data
    for key in path[:-1]:
        target = target.setdefault(key, {})
    target[path[-1]] = value
    with pytest.raises(MissionConfigError, match=message):
        parse_mission(data, "test.yaml")


def test_bad_uavs_are_refused(default_data: dict) -> None:
    data = copy.deepcopy(default_data)
    data["mission"]["uavs"][0]["preset"] = "phantom_4"
    with pytest.raises(MissionConfigError, match="unknown UAV preset 'phantom_4'"):
        parse_mission(data)
    data = copy.deepcopy(default_data)
    data["mission"]["uavs"][0]["goal_height"] = 20.0
    with pytest.raises(MissionConfigError, match="below the scenario's minimum height above terrain 35"):
        parse_mission(data)
    data = copy.deepcopy(default_data)  # the minimum has one source, the scenario
    data["mission"]["uavs"][0]["min_height_above_terrain"] = 40.0
    with pytest.raises(MissionConfigError, match="is the scenario's"):
        parse_mission(data)
    data = copy.deepcopy(default_data)
    data["mission"]["uavs"].append(dict(data["mission"]["uavs"][0]))
    with pytest.raises(MissionConfigError, match="duplicate UAV ids"):
        parse_mission(data)


def test_unreadable_files_give_clear_errors(tmp_path) -> None:
    with pytest.raises(MissionConfigError, match="cannot read mission file"):
        load_mission(tmp_path / "missing.yaml")
    broken = tmp_path / "broken.yaml"
    broken.write_text("mission: [unclosed\n")
    with pytest.raises(MissionConfigError, match="not valid YAML"):
        load_mission(broken)


def test_node_parameters_follow_the_mission(default_data: dict, tmp_path) -> None:
    data = copy.deepcopy(default_data)
    data["mission"]["uavs"].append(
        {"id": "uav1", "preset": "mavic_2_enterprise_dual", "camera": "mavic_2_enterprise_dual",
         "goal_height": 60.0})
    config = parse_mission(data)
    params = node_parameters(config, tmp_path, "run-1")
    assert params["sim_uav"]["uav_ids"] == ["uav0", "uav1"]
    assert params["sim_uav"]["uav_presets"] == ["matrice_210_v2", "mavic_2_enterprise_dual"]
    assert params["coverage_node"]["run_id"] == "run-1"
    assert params["controller_uav1"]["goal_height"] == 60.0
    assert params["planner"]["goal_heights"] == [55.0, 60.0]  # the lawnmower's spacing, per UAV
    assert all("min_height_above_terrain" not in params[f"controller_{u}"] for u in ("uav0", "uav1"))
    assert params["mcap_recorder"]["output"] == str(tmp_path / "mission.mcap")
