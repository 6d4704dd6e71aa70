"""``run_mission --compose``: every node in one process, still over topics and recorded."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from sar_mission.component_container import COMPONENTS, component_class, read_spec
from sar_mission.mission_config import (MissionConfigError, default_mission_path, load_mission, node_arguments,
                                        process_specs)

SHORT_S = 40.0


def default_config():
    config = load_mission(default_mission_path())
    config.end_sim_time = SHORT_S
    config.end_eta_target = 1.0
    return config


def test_every_node_of_a_simulated_mission_is_composable() -> None:
    config = default_config()
    for spec in process_specs(config):
        assert (spec.package, spec.executable) in COMPONENTS, spec
    for planner in ("hedac", "lawnmower"):
        config.planner = planner
        for spec in process_specs(config):
            assert component_class(spec.package, spec.executable).__name__


def test_unknown_components_and_bad_specs_are_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="cannot be composed"):
        component_class("mavlink_bridge", "mavlink_bridge")
    bad = tmp_path / "spec.json"
    bad.write_text(json.dumps([{"name": "x", "package": "sim_uav"}]), encoding="utf-8")
    with pytest.raises(ValueError, match="lacks"):
        read_spec(bad)
    assert node_arguments("p.yaml", "/uav0") == ["--ros-args", "--params-file", "p.yaml", "-r", "__ns:=/uav0"]
    assert node_arguments("p.yaml", "") == ["--ros-args", "--params-file", "p.yaml"]


def test_mavlink_missions_are_not_composed(tmp_path: Path) -> None:
    from sar_mission.harness import build_processes

    config = default_config()
    config.autopilot = "mavlink"
    with pytest.raises(MissionConfigError, match="compose"):
        build_processes(config, tmp_path, {"ROS_DOMAIN_ID": "0"}, "run", compose=True)


@pytest.mark.slow
def test_composed_mission_computes_what_the_cores_compute_and_records_it(tmp_path: Path, ros_domain: int) -> None:
    """One process: the same eta at every capture as the in-process cores (hence as the
    process-per-node graph, tests/mission/test_core_loop.py), every topic in the MCAP."""
    from rosbags.highlevel import AnyReader

    from sar_mission.core_loop import run_core_loop
    from sar_mission.harness import COMPOSED_PROCESS, HARNESS_PROCESS, run_mission
    from sar_common import names
    from sar_mission.mcap_data import load_run

    config = default_config()
    run_dir = tmp_path / "run"
    result = run_mission(config, run_dir, domain_id=ros_domain, progress=False, compose=True)
    assert result.ok, result.reason
    assert result.exit_codes == {COMPOSED_PROCESS: 0}
    assert set(result.cpu_ms_per_sim_s) == {COMPOSED_PROCESS, HARNESS_PROCESS}
    assert result.summary["recording_losses"]["total"] == 0

    run = load_run(run_dir / "mission.mcap")
    graph_eta = {round(float(t), 6): float(e) for t, e in zip(run.status.t, run.status.eta)}
    loop = run_core_loop(config, SHORT_S)
    assert loop.images == 20
    for t, eta in loop.eta_samples:
        assert graph_eta[round(t, 6)] == pytest.approx(eta, rel=0.0, abs=1e-9), f"eta at t = {t} s"

    with AnyReader([run_dir / "mission.mcap"]) as reader:
        topics = {c.topic: c.msgcount for c in reader.connections}
        odometry = [c for c in reader.connections if c.topic == names.uav_topic("uav0", names.ODOMETRY)]
        last = None
        for connection, _, raw in reader.messages(connections=odometry):
            last = reader.deserialize(raw, connection.msgtype)
    per_uav = [names.uav_topic("uav0", t) for t in (names.ODOMETRY, names.SETPOINT, names.CAMERA_CAPTURE,
                                                      names.REFERENCE_ROUTE, names.CONTROLLER_STATUS)]
    for topic in [names.CLOCK, names.TERRAIN_ELEVATION, names.SEARCH_AREA, names.SEARCH_STATUS,
                  names.POTENTIAL, "/rosout"] + per_uav:
        assert topics.get(topic, 0) > 0, f"{topic} not recorded: {sorted(topics)}"
    assert topics[per_uav[0]] >= int(SHORT_S / config.dt)
    last_stamp = last.header.stamp.sec + 1e-9 * last.header.stamp.nanosec
    assert SHORT_S - 1e-6 <= last_stamp <= SHORT_S + 1.0 + 1e-6  # the sim runs to the end + 1 s at most
