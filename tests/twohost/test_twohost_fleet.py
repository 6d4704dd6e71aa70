"""More aircraft on separate hosts: two aircraft on two onboard hosts, and the MAVLink autopilot
on the aircraft's host (network namespaces joined by veth links, as test_twohost_mission.py)."""
from __future__ import annotations

from pathlib import Path

import pytest

from twohost_testlib import (DEFAULT_MISSION, SPLIT_DOMAIN, TWO_UAV_MISSION, RoleRun, ground_and_onboard,
                             role_args, run_roles, summary_of)


@pytest.mark.slow
@pytest.mark.timeout(1200)
def test_two_aircraft_on_two_onboard_hosts(tmp_path: Path, network) -> None:
    """Two aircraft, each on its own host, and the ground host, joined by a bridge."""
    duration = 60.0
    net = network("t13c", ["g", "a", "b"], 13)
    ground, first, second = net.hosts
    runs = [
        RoleRun(ground, role_args(TWO_UAV_MISSION, duration, SPLIT_DOMAIN, "ground", [first.address, second.address]),
                tmp_path / "ground", tmp_path / "ground.log"),
        RoleRun(first, role_args(TWO_UAV_MISSION, duration, SPLIT_DOMAIN, "onboard",
                                 [ground.address, second.address], ["uav0"]),
                tmp_path / "uav0", tmp_path / "uav0.log"),
        RoleRun(second, role_args(TWO_UAV_MISSION, duration, SPLIT_DOMAIN, "onboard",
                                  [ground.address, first.address], ["uav1"]),
                tmp_path / "uav1", tmp_path / "uav1.log"),
    ]
    run_roles(runs, timeout=900)
    summary = summary_of(runs[0].out)
    assert all(r.result()["ok"] for r in runs)
    assert summary["run"]["status_valid"] and summary["violation_count"] == 0
    assert summary["recording_losses"] == {"total": 0}
    assert summary["images"]["per_uav"]["uav0"] > 0 and summary["images"]["per_uav"]["uav1"] > 0
    assert summary["uavs"]["uav1"]["distance_flown_m"] > 100.0
    assert summary["final_eta"] > 0.0 and summary["link"]["gap_count"] == 0
    # each aircraft's host ran its own controller; the simulated vehicles run with the first UAV
    assert (runs[2].out / "params" / "controller_uav1.yaml").exists()
    assert not (runs[2].out / "params" / "sim_uav.yaml").exists()
    assert (runs[1].out / "params" / "sim_uav.yaml").exists()


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_mavlink_autopilot_on_the_aircraft_host(tmp_path: Path, network) -> None:
    """With the MAVLink autopilot the aircraft's host runs its bridge and the vehicle
    simulator (MAVLink on the host's own loopback, inside its namespace), the ground the rest."""
    duration = 40.0  # wall seconds since the first pose
    net = network("t13d", ["g", "a"], 16)
    runs = ground_and_onboard(tmp_path, net, DEFAULT_MISSION, duration)
    for run in runs:
        run.args += ["--autopilot", "mavlink"]
    run_roles(runs, timeout=600)
    summary = summary_of(runs[0].out)
    assert all(r.result()["ok"] for r in runs)
    assert summary["run"]["status_valid"] and summary["images"]["total"] > 0 and summary["final_eta"] > 0.0
    assert summary["violation_count"] == 0 and summary["recording_losses"] == {"total": 0}
    assert sorted(p.name for p in (runs[1].out / "params").iterdir()) == [
        "bridge_uav0.yaml", "controller_uav0.yaml", "onboard_recorder.yaml"]
    assert (runs[1].out / "logs" / "vehicle_sim_uav0.log").exists()
    assert not (runs[0].out / "logs" / "bridge_uav0.log").exists()
