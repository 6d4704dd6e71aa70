"""The ros2 launch file's graph, built with stand-ins for launch/launch_ros (not installed here).

The stand-ins only record what the file asks for; what is checked is the file's own logic:
which nodes it starts for each autopilot and with which parameters (package defaults, then
what the mission implies, then the mission's own overrides).
"""
from __future__ import annotations

import importlib.util
import sys
import types
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[2]
LAUNCH_FILE = REPO / "src" / "sar_mission" / "launch" / "search_mission.launch.py"


class _Recorded:
    def __init__(self, *args, **kwargs) -> None:
        self.args, self.kwargs = args, kwargs


class _LaunchConfiguration:
    values: dict[str, str] = {}

    def __init__(self, name: str) -> None:
        self.name = name

    def perform(self, _context) -> str:
        return self.values[self.name]


@pytest.fixture
def launch_module(monkeypatch):
    stubs = {
        "launch": types.ModuleType("launch"),
        "launch.actions": types.ModuleType("launch.actions"),
        "launch.substitutions": types.ModuleType("launch.substitutions"),
        "launch_ros": types.ModuleType("launch_ros"),
        "launch_ros.actions": types.ModuleType("launch_ros.actions"),
    }
    stubs["launch"].LaunchDescription = _Recorded
    stubs["launch.actions"].DeclareLaunchArgument = _Recorded
    stubs["launch.actions"].OpaqueFunction = _Recorded
    stubs["launch.actions"].SetEnvironmentVariable = _Recorded
    stubs["launch.substitutions"].LaunchConfiguration = _LaunchConfiguration
    stubs["launch_ros.actions"].Node = _Recorded
    for name, module in stubs.items():
        monkeypatch.setitem(sys.modules, name, module)
    # no __pycache__ beside the launch file: colcon installs that folder's files
    monkeypatch.setattr(sys, "dont_write_bytecode", True)
    spec = importlib.util.spec_from_file_location("search_mission_launch", LAUNCH_FILE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _actions(module, mission: Path, run_dir: Path) -> list[_Recorded]:
    _LaunchConfiguration.values = {"mission": str(mission), "run_dir": str(run_dir), "live": "false"}
    description = module.generate_launch_description()
    (opaque,) = [a for a in description.args[0] if a.kwargs.get("function")]
    return opaque.kwargs["function"](None)


def _graph(module, mission: Path, run_dir: Path) -> dict[tuple[str, str], dict]:
    graph = {}
    for node in _actions(module, mission, run_dir):
        kw = node.kwargs
        if "package" not in kw:  # an environment variable
            continue
        merged: dict = {}
        for entry in kw["parameters"]:
            if isinstance(entry, str):  # a package's default YAML file
                document = yaml.safe_load(Path(entry).read_text())
                (key,) = [k for k in document if k.split("/")[-1] == kw["name"]]  # "name" or "/**/name"
                merged.update(document[key]["ros__parameters"])
            else:
                merged.update(entry)
        graph[(kw.get("namespace", ""), kw["executable"])] = merged
    return graph


def _mission(tmp_path: Path, autopilot: str, nodes: dict) -> Path:
    from sar_mission.mission_config import default_mission_path

    data = yaml.safe_load(default_mission_path().read_text())
    data["mission"]["autopilot"] = autopilot
    data["nodes"] = nodes
    path = tmp_path / f"{autopilot}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_simulated_graph_with_mission_overrides(launch_module, tmp_path: Path) -> None:
    mission = _mission(tmp_path, "sim", {"coverage_node": {"status_period": 3.0}})
    graph = _graph(launch_module, mission, tmp_path / "run")
    executables = {exe for _, exe in graph}
    assert {"mcap_recorder", "terrain_server", "coverage_node", "sim_uav"} <= executables
    assert "mavlink_bridge" not in executables
    assert graph[("", "coverage_node")]["status_period"] == 3.0  # the mission's override wins
    # on the simulator's /clock, except the nodes that read no clock (stamped by their inputs)
    # the recorder's simulated time is the /clock it records: no second /clock subscription
    assert graph[("", "mcap_recorder")]["log_time_from"] == "recorded_clock"
    assert graph[("", "mcap_recorder")]["use_sim_time"] is False
    assert graph[("", "hedac_planner")]["use_sim_time"] is False and graph[("", "viz_node")]["use_sim_time"] is False
    assert graph[("", "coverage_node")]["use_sim_time"] is False
    assert graph[("uav0", "mpc_controller")]["use_sim_time"] is False
    assert graph[("", "mcap_recorder")]["output"].startswith(str((tmp_path / "run").resolve()))


def test_mavlink_graph_has_a_bridge_per_uav_and_no_simulator(launch_module, tmp_path: Path) -> None:
    url = "serial:/dev/ttyUSB0:921600"
    mission = _mission(tmp_path, "mavlink", {"bridge_uav0": {"connection_url": url}})
    graph = _graph(launch_module, mission, tmp_path / "run")
    assert ("", "sim_uav") not in graph
    bridge = graph[("uav0", "mavlink_bridge")]
    assert bridge["connection_url"] == url and bridge["uav_id"] == "uav0"
    assert all(params.get("use_sim_time") is False for params in graph.values())
    assert graph[("", "mcap_recorder")]["log_time_from"] == "node_clock"  # system time: there is no /clock


def test_nodes_get_the_projects_dds_profile_unless_the_user_chose_one(launch_module, tmp_path: Path,
                                                                      monkeypatch) -> None:
    from sar_common.dds_profile import PROFILE_FILE, PROFILE_VARIABLES

    mission = _mission(tmp_path, "sim", {})

    def environment() -> list[tuple]:
        return [a.args for a in _actions(launch_module, mission, tmp_path / "run") if "package" not in a.kwargs]

    for key in PROFILE_VARIABLES:
        monkeypatch.delenv(key, raising=False)
    assert environment() == [("FASTRTPS_DEFAULT_PROFILES_FILE", str(PROFILE_FILE))]
    monkeypatch.setenv("FASTDDS_DEFAULT_PROFILES_FILE", "/etc/my_profile.xml")
    assert environment() == []
