"""The pieces of the two-host split without a network: roles, the link profile, the
ground's link watch, the link summary, the aircraft's link-loss policy and hold."""
from __future__ import annotations

import importlib.util
import math
import sys
import types
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from sar_common.grid import GridSpec
from sar_common.presets import uav_limits
from sar_common.safety import SafetyLimits
from sar_mission.link_profile import LinkProfileError, link_profile_xml
from sar_mission.link_watch import LinkWatch, parse_event, simulator_finished, stall_reason
from sar_mission.mcap_data import link_summary
from sar_mission.mission_config import (
    MissionConfigError,
    load_mission,
    node_parameters,
    process_specs,
    role_process_specs,
    split_role_parameters,
)
from mpc_controller import link_loss
from mpc_controller.controller import LockstepGate, MpcTrackingController, VehicleState
from mpc_controller.route_tracking import Terrain

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / "src" / "sar_mission" / "config"
NS = "{http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles}"


def test_roles_split_the_graph_once() -> None:
    config = load_mission(CONFIG / "two_uav_mission.yaml")
    config.live_view = config.viz = False
    everything = [s.name for s in process_specs(config)]
    assert [s.name for s in role_process_specs(config, "all")] == everything
    ground = [s.name for s in role_process_specs(config, "ground")]
    first = [s.name for s in role_process_specs(config, "onboard", ["uav0"])]
    second = [s.name for s in role_process_specs(config, "onboard", ["uav1"])]
    assert ground == ["mcap_recorder", "terrain_server", "coverage_node", "planner"]
    config.live_view = config.viz = True
    assert [s.name for s in role_process_specs(config, "ground")][-2:] == ["viz_node", "live_view"]
    assert "live_view" not in [s.name for s in role_process_specs(config, "onboard", ["uav0"])]
    config.live_view = config.viz = False
    assert first == ["onboard_recorder", "controller_uav0", "sim_uav"]  # the simulated vehicles: with the first UAV
    assert second == ["onboard_recorder", "controller_uav1"]
    assert sorted(ground + first[1:] + second[1:]) == sorted(everything)


def test_roles_refuse_bad_pairings() -> None:
    config = load_mission(CONFIG / "default_mission.yaml")
    with pytest.raises(MissionConfigError, match="needs --uav"):
        role_process_specs(config, "onboard")
    with pytest.raises(MissionConfigError, match="uav7"):
        role_process_specs(config, "onboard", ["uav7"])
    with pytest.raises(MissionConfigError, match="ground role runs no aircraft"):
        role_process_specs(config, "ground", ["uav0"])
    with pytest.raises(MissionConfigError, match="role must be one of"):
        role_process_specs(config, "relay")


def test_mavlink_onboard_role_carries_its_bridge(tmp_path: Path) -> None:
    config = load_mission(CONFIG / "two_uav_mission.yaml")
    config.autopilot = "mavlink"
    assert [s.name for s in role_process_specs(config, "onboard", ["uav1"])] == [
        "onboard_recorder", "controller_uav1", "bridge_uav1"]
    assert "bridge_uav0" not in [s.name for s in role_process_specs(config, "ground")]


def test_split_parameters_turn_on_link_loss(tmp_path: Path) -> None:
    config = load_mission(CONFIG / "default_mission.yaml")
    implied = node_parameters(config, tmp_path, "run")
    assert "link_loss_timeout" not in implied["controller_uav0"]
    split_role_parameters(config, implied, ["uav0"])
    assert implied["controller_uav0"]["link_loss_timeout"] > 0
    assert implied["sim_uav"]["ground_link_timeout"] > 0
    assert implied["sim_uav"]["startup_timeout"] >= 120
    assert "/uav0/camera/image_raw" in implied["mcap_recorder"]["topics_exclude"]  # no raw image crosses
    log = implied["onboard_recorder"]
    assert log["output"] == str(tmp_path / "onboard.mcap")
    assert "/uav0/setpoint/velocity" in log["topics_include"] and "/uav0/planner/route" not in log["topics_include"]
    # stamped with simulated time from the /clock it records (no second /clock subscription)
    assert log["log_time_from"] == "recorded_clock" and "/clock" in log["topics_include"]


def test_link_profile_is_unicast_udp_between_hosts() -> None:
    root = ET.fromstring(link_profile_xml(["10.1.0.2", "10.1.0.3", "10.1.0.2"], lease_s=4.0))
    (participant,) = root.iter(f"{NS}participant")
    assert participant.get("is_default_profile") == "true"
    assert [t.text for t in root.iter(f"{NS}type")] == ["SHM", "UDPv4"]  # SHM: within a host only
    assert participant.find(f"{NS}rtps/{NS}useBuiltinTransports").text == "false"
    peers = [a.text for a in participant.iter(f"{NS}address")]
    assert peers == ["127.0.0.1", "10.1.0.2", "10.1.0.3"]
    lease = participant.find(f"{NS}rtps/{NS}builtin/{NS}discovery_config/{NS}leaseDuration")
    assert lease.find(f"{NS}sec").text == "4"
    assert int(root.find(f".//{NS}maxInitialPeersRange").text) >= 16


@pytest.mark.parametrize("peers, message", [
    ([], "at least one"), (["ground.local"], "not an IPv4 address"), (["fe80::1"], "only IPv4"),
])
def test_link_profile_refuses_bad_peers(peers: list[str], message: str) -> None:
    with pytest.raises(LinkProfileError, match=message):
        link_profile_xml(peers)


def test_link_profile_refuses_an_announcement_longer_than_the_lease() -> None:
    with pytest.raises(LinkProfileError, match="shorter than the lease"):
        link_profile_xml(["10.0.0.2"], lease_s=2.0, announcement_s=3.0)


def test_link_watch_marks_each_gap_once() -> None:
    watch = LinkWatch(["uav0", "uav1"], timeout_s=3.0)
    assert watch.poll(100.0) == []  # never heard: starting, not lost
    assert watch.heard("uav0", 10.0, 5.0) is None
    assert watch.poll(12.9) == []
    (lost,) = watch.poll(13.0)
    assert lost["event"] == "link_lost" and lost["uav_id"] == "uav0" and lost["t"] == 5.0
    assert watch.poll(20.0) == [] and watch.lost() == {"uav0": 5.0}
    restored = watch.heard("uav0", 25.0, 20.0)
    assert restored["event"] == "link_restored" and restored["gap_wall_s"] == 15.0 and restored["gap_sim_s"] == 15.0
    assert watch.lost() == {} and watch.heard("uav0", 25.1, 20.1) is None


def test_a_stall_behind_a_lost_link_says_so() -> None:
    assert stall_reason(98.0, 60.0, {}) == "simulated time stalled at 98.0 s for 60 s (see logs/)"
    assert stall_reason(98.0, 60.0, {"uav1": 97.5, "uav0": 98.0}) == (
        "simulated time stalled at 98.0 s for 60 s: no link to uav0 since t = 98.0 s, uav1 since t = 97.5 s; "
        "the aircraft may have ended its mission while the link was down (its onboard recording holds the rest)")


def test_the_simulators_end_is_read_from_its_event_and_bad_events_are_ignored() -> None:
    finished = '{"source": "sim_uav", "event": "finished", "t": 61.0, "counters": {"uav0": {}, "uav1": {}}}'
    assert simulator_finished(parse_event(finished)) == (61.0, ["uav0", "uav1"])
    assert simulator_finished(parse_event(finished.encode())) == (61.0, ["uav0", "uav1"])  # CDR bytes too
    for text in ("not json", "[1, 2]", "\"finished\"", b"\xff\xfe{"):
        assert parse_event(text) is None, text
    for event in ({"source": "sim_uav", "event": "started", "t": 0.0},
                  {"source": "link_watch", "event": "finished", "t": 61.0, "counters": {"uav0": {}}},
                  {"source": "sim_uav", "event": "finished", "t": "late", "counters": {"uav0": {}}},
                  {"source": "sim_uav", "event": "finished", "t": float("nan"), "counters": {"uav0": {}}},
                  {"source": "sim_uav", "event": "finished", "t": True, "counters": {"uav0": {}}},
                  {"source": "sim_uav", "event": "finished", "t": 61.0, "counters": ["uav0"]}):
        assert simulator_finished(event) is None, event
    assert simulator_finished({"source": "sim_uav", "event": "finished"}) == (0.0, [])


def test_link_summary_pairs_the_events() -> None:
    events = [
        {"source": "sim_uav", "event": "started", "t": 0.0},
        {"source": "link_watch", "event": "link_lost", "uav_id": "uav0", "t": 40.0},
        {"source": "sim_uav", "event": "ground_link_restored", "t": 55.0},
        {"source": "link_watch", "event": "link_restored", "uav_id": "uav0", "t": 56.0, "lost_t": 40.0,
         "gap_sim_s": 16.0, "gap_wall_s": 15.2},
        {"source": "link_watch", "event": "link_lost", "uav_id": "uav1", "t": 90.0},
    ]
    summary = link_summary(events)
    assert summary["gap_count"] == 1
    assert summary["gaps"][0] == {"uav_id": "uav0", "lost_t": 40.0, "restored_t": 56.0, "gap_sim_s": 16.0,
                                  "gap_wall_s": 15.2}
    assert summary["open_at_end"] == [{"uav_id": "uav1", "lost_t": 90.0}]
    assert summary["onboard_events"] == [{"event": "ground_link_restored", "t": 55.0}]


def test_link_loss_phases_in_order() -> None:
    policy = link_loss.LinkLossPolicy(link_loss.LinkLossSettings(timeout=3.0, keep_route_s=10.0, hold_s=20.0,
                                                                 return_home=True, home_radius=15.0))
    policy.see_position(0.0, 0.0)
    policy.see_position(500.0, 500.0)  # home is the first position
    assert policy.phase_at(1.0, 300.0, 0.0) == link_loss.NORMAL
    policy.declare_lost(100.0)
    assert policy.phase_at(105.0, 300.0, 0.0) == link_loss.KEEP_ROUTE
    assert policy.phase_at(115.0, 300.0, 0.0) == link_loss.HOLD
    assert policy.phase_at(131.0, 300.0, 0.0) == link_loss.RETURN_HOME
    assert policy.phase_at(160.0, 10.0, 0.0) == link_loss.HOLD_HOME
    assert policy.phase_at(161.0, 30.0, 0.0) == link_loss.HOLD_HOME  # drifting out does not fly home again
    policy.restored()
    assert policy.phase_at(162.0, 30.0, 0.0) == link_loss.NORMAL and policy.losses == 1


def test_link_loss_without_return_home_holds() -> None:
    policy = link_loss.LinkLossPolicy(link_loss.LinkLossSettings(timeout=3.0, keep_route_s=5.0, hold_s=5.0))
    policy.see_position(0.0, 0.0)
    policy.declare_lost(0.0)
    assert policy.phase_at(1000.0, 800.0, 0.0) == link_loss.HOLD


@pytest.mark.parametrize("field, value", [("timeout", -1.0), ("keep_route_s", math.nan), ("home_radius", 0.0)])
def test_link_loss_settings_refuse_bad_values(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=field):
        link_loss.LinkLossSettings(**{field: value})


def _controller(min_height: float) -> MpcTrackingController:
    grid = GridSpec(-500.0, -500.0, 10.0, 100, 100)
    controller = MpcTrackingController(uav_limits("matrice_210_v2"))
    controller.set_terrain(Terrain(grid, np.zeros(grid.shape)))
    fence = np.array([[-400.0, -400.0], [400.0, -400.0], [400.0, 400.0], [-400.0, 400.0]])
    controller.set_safety(SafetyLimits(min_height, 150.0, fence, 5.0))
    return controller


def test_hold_is_guarded() -> None:
    """Holding at a safe height is a zero velocity; holding below the minimum climbs."""
    controller = _controller(35.0)
    safe = controller.hold(VehicleState(10.0, np.array([0.0, 0.0, 55.0]), np.zeros(3), 0.0), link_loss.HOLD)
    assert safe.mode == link_loss.HOLD and np.allclose(safe.velocity, 0.0) and safe.height_above_terrain == 55.0
    low = controller.hold(VehicleState(10.0, np.array([0.0, 0.0, 20.0]), np.zeros(3), 0.0), link_loss.HOLD)
    assert low.velocity[2] > 0.0 and low.guard.intervened


def test_gate_take_hands_over_uncovered_odometry() -> None:
    gate = LockstepGate(1.0)
    gate.set_route_epoch(3.0)
    gate.offer(7.2, "odom")
    assert gate.ready() is None  # the route does not cover epoch 7
    assert gate.take() == (7.2, "odom") and gate.take() is None


class _Recorded:
    def __init__(self, *args, **kwargs) -> None:
        self.args, self.kwargs = args, kwargs


class _Config:
    values: dict[str, str] = {}

    def __init__(self, name: str) -> None:
        self.name = name

    def perform(self, _context) -> str:
        return self.values[self.name]


def _launch(monkeypatch, role: str, values: dict[str, str]) -> list[_Recorded]:
    stubs = {name: types.ModuleType(name) for name in
             ("launch", "launch.actions", "launch.substitutions", "launch_ros", "launch_ros.actions")}
    stubs["launch"].LaunchDescription = _Recorded
    for name in ("DeclareLaunchArgument", "OpaqueFunction", "SetEnvironmentVariable"):
        setattr(stubs["launch.actions"], name, _Recorded)
    stubs["launch.substitutions"].LaunchConfiguration = _Config
    stubs["launch_ros.actions"].Node = _Recorded
    stubs["launch"].actions, stubs["launch"].substitutions = stubs["launch.actions"], stubs["launch.substitutions"]
    stubs["launch_ros"].actions = stubs["launch_ros.actions"]
    for name, module in stubs.items():
        monkeypatch.setitem(sys.modules, name, module)
    monkeypatch.setattr(sys, "dont_write_bytecode", True)
    spec = importlib.util.spec_from_file_location(f"{role}_launch", REPO / "src" / "sar_mission" / "launch"
                                                  / f"{role}.launch.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    _Config.values = values
    (opaque,) = [a for a in module.generate_launch_description().args[0] if a.kwargs.get("function")]
    return opaque.kwargs["function"](None)


def test_role_launch_files(monkeypatch, tmp_path: Path) -> None:
    mission = str(CONFIG / "two_uav_mission.yaml")
    ground = _launch(monkeypatch, "ground", {"mission": mission, "run_dir": str(tmp_path / "g"),
                                             "peers": "10.0.0.2, 10.0.0.3"})
    env = [a.args for a in ground if "package" not in a.kwargs]
    assert env == [("FASTRTPS_DEFAULT_PROFILES_FILE", str(tmp_path / "g" / "fastdds_link.xml")),
                   ("FASTDDS_DEFAULT_PROFILES_FILE", str(tmp_path / "g" / "fastdds_link.xml"))]
    assert "10.0.0.3" in (tmp_path / "g" / "fastdds_link.xml").read_text()
    executables = [a.kwargs["executable"] for a in ground if "package" in a.kwargs]
    assert executables[:4] == ["mcap_recorder", "terrain_server", "coverage_node", "hedac_planner"]
    assert set(executables[4:]) <= {"viz_node", "live_view"}  # the mission's visualisation, on the ground

    onboard = _launch(monkeypatch, "onboard", {"mission": mission, "run_dir": str(tmp_path / "a"),
                                               "peers": "10.0.0.1", "uav": "uav1"})
    nodes = {a.kwargs["name"]: a.kwargs for a in onboard if "package" in a.kwargs}
    assert sorted(nodes) == ["mpc_controller", "onboard_recorder"]
    controller = nodes["mpc_controller"]
    assert controller["namespace"] == "uav1"
    assert controller["parameters"][-1]["link_loss_timeout"] > 0 and controller["parameters"][-1]["uav_id"] == "uav1"


@pytest.mark.parametrize("argv, message", [
    (["--role", "onboard"], "needs --uav"),
    (["--role", "onboard", "--uav", "uav9"], "uav9"),
    (["--role", "ground", "--uav", "uav0"], "ground role runs no aircraft"),
    (["--role", "ground", "--peer", "ground-station"], "not an IPv4 address"),
    (["--role", "ground", "--compare"], "--compare"),
    (["--role", "onboard", "--uav", "uav0", "--compose"], "--compose"),
])
def test_run_mission_refuses_bad_role_arguments(argv: list[str], message: str, capsys, tmp_path: Path) -> None:
    from sar_mission.harness import main

    assert main(argv + ["--out", str(tmp_path / "run")]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "run").exists()  # refused before anything started
