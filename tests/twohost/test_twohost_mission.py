"""Ground station and aircraft on separate hosts: network namespaces joined by veth links.

Each host is a namespace with its own loopback; the link profile is UDP only, so nothing
but the veth joins them. Every role is the real ``run_mission --role ...`` command. The
fleet cases (two aircraft, the MAVLink autopilot) are in test_twohost_fleet.py.
"""
from __future__ import annotations

import json
import math
import subprocess
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pytest

from sar_mission.harness import AWAITING_SIMULATOR_END
from twohost_testlib import (DEFAULT_MISSION, RoleRun, ground_and_onboard, mission_events, read_mcap, run_roles,
                             summary_of, wait_until)

ONE_HOST_DOMAIN = 73  # the one-host reference, in a namespace of its own


@pytest.mark.slow
@pytest.mark.timeout(1500)
def test_two_hosts_fly_the_one_host_mission(tmp_path: Path, network) -> None:
    """A 120 s mission split over two namespaces gives the one-host eta (within 0.01),
    no violation, no recording loss, and its traffic went over the veth."""
    from sar_mission.processes import find_executable

    duration = 120.0
    one = tmp_path / "one_host"
    alone = network(None, ["one13"], 0)  # the reference in a namespace of its own: no other run's DDS reaches it
    subprocess.run(alone.hosts[0].exec_prefix() + [
        str(find_executable("sar_mission", "run_mission")), "--config", str(DEFAULT_MISSION),
        "--duration", str(duration), "--domain-id", str(ONE_HOST_DOMAIN), "--quiet", "--out", str(one)],
        check=True, timeout=900, stdout=subprocess.DEVNULL)
    reference = summary_of(one)
    alone.close()

    net = network("t13a", ["g", "a"], 11)
    before = net.hosts[1].link_bytes()
    runs = ground_and_onboard(tmp_path / "split", net, DEFAULT_MISSION, duration)
    run_roles(runs, timeout=1000)
    rx, tx = (after - b for after, b in zip(net.hosts[1].link_bytes(), before))
    split = summary_of(runs[0].out)

    assert runs[0].result()["ok"] and runs[1].result()["ok"]
    assert split["run"]["status_valid"] and split["images"]["total"] == reference["images"]["total"] > 0
    assert abs(split["final_eta"] - reference["final_eta"]) <= 0.01, (split["final_eta"], reference["final_eta"])
    assert split["final_eta"] > 0.0
    assert split["violation_count"] == 0 and split["violations"] == []
    assert split["recording_losses"] == {"total": 0}
    assert split["link"]["gap_count"] == 0 and split["link"]["open_at_end"] == []
    # what the ground recorded came over the link: the aircraft sent more than the recording holds
    assert tx > 0.5 * (runs[0].out / "mission.mcap").stat().st_size and rx > 0
    for run in runs:  # every node had the link profile (UDP between hosts, the other host as its peer)
        profile = (run.out / "fastdds_link.xml").read_text()
        assert "<type>UDPv4</type>" in profile and "<useBuiltinTransports>false" in profile
    assert net.hosts[1].address in (runs[0].out / "fastdds_link.xml").read_text()


def _point_in_polygon(x: float, y: float, polygon: np.ndarray) -> bool:
    inside = False
    n = len(polygon)
    for i in range(n):
        (x1, y1), (x2, y2) = polygon[i], polygon[(i + 1) % n]
        if (y1 > y) != (y2 > y) and x < x1 + (y - y1) * (x2 - x1) / (y2 - y1):
            inside = not inside
    return inside


def _paced_mission(tmp_path: Path) -> Path:
    """The default mission with the aircraft's lockstep held to at most 4x real time (the
    tests time their cuts in wall seconds from the aircraft's progress lines)."""
    import yaml

    mission = yaml.safe_load(DEFAULT_MISSION.read_text())
    mission["nodes"] = {"sim_uav": {"real_time_factor": 4.0}}
    path = tmp_path / "mission_paced.yaml"
    path.write_text(yaml.safe_dump(mission))
    return path


def _link_cut(net, cut_at: float, cut_s: float, record: dict[str, Any],
              at_up: Callable[[list[RoleRun]], dict[str, Any]]) -> Callable[[list[RoleRun]], None]:
    """What run_roles does while the roles run: once the aircraft's progress reaches ``cut_at``
    simulated seconds, the link goes down for ``cut_s`` wall seconds; ``record`` gets the
    simulated time at the cut (``sim_before``) and, just before the link is back, ``at_up(runs)``."""
    def cut_link(runs: list[RoleRun]) -> None:
        wait_until(lambda: runs[1].sim_time >= cut_at, 600, f"simulated time {cut_at} s on the aircraft")
        record["sim_before"] = runs[1].sim_time
        net.hosts[1].link_down()
        time.sleep(cut_s)
        record.update(at_up(runs))
        net.hosts[1].link_up()

    return cut_link


@pytest.mark.slow
@pytest.mark.timeout(1200)
def test_link_cut_for_15_s(tmp_path: Path, network) -> None:
    """The link goes down for 15 s mid-mission (longer than the DDS lease): the aircraft
    flies its last route, then holds, inside the guard; simulated time runs on; every
    capture reaches the coverage after the link returns; the recording marks the gap.

    The cut is timed by the aircraft's progress lines (every 2 wall seconds), so the
    simulated time it falls at depends on the loop's speed: unbounded, a fast machine cut
    at 98 of 110 s and the aircraft ended its mission during the cut, unheard by the ground.
    The aircraft's lockstep is held to at most 4x real time (sim_uav real_time_factor), so
    the cut falls in the first half of the flight on any machine."""
    from sar_common.ros.conversions import polygon_from_msg, raster_from_msg

    duration, cut_at, cut_s = 110.0, 40.0, 15.0
    net = network("t13b", ["g", "a"], 12)
    runs = ground_and_onboard(tmp_path, net, _paced_mission(tmp_path), duration)
    cut = {}
    run_roles(runs, timeout=900, during=_link_cut(net, cut_at, cut_s, cut,
                                                  lambda runs: {"sim_at_up": runs[1].sim_time}))
    ground = summary_of(runs[0].out)
    # simulated time ran on while the link was down (the aircraft's own lockstep, paced at wall time)
    assert cut["sim_at_up"] - cut["sim_before"] >= 0.5 * cut_s
    assert cut["sim_before"] <= 0.6 * duration, cut  # the pace held the cut in the first half

    # the ground marks the gap: one link_lost .. link_restored, in /mission/events and summary.json
    (gap,) = ground["link"]["gaps"]
    assert gap["uav_id"] == "uav0" and cut_s - 4.0 <= gap["gap_wall_s"] <= cut_s + 10.0
    assert ground["link"]["open_at_end"] == []
    events = mission_events(runs[0].out / "mission.mcap")
    assert [e["event"] for e in events if e.get("source") == "link_watch"] == ["link_lost", "link_restored"]
    assert sum(ground["recording_losses"].get(t, 0) for t in ("/clock", "/uav0/odom")) > 0  # telemetry: keep-last

    # every capture made, during the cut too, is counted by the coverage node
    (finished,) = [e for e in events if e.get("source") == "sim_uav" and e["event"] == "finished"]
    sent = finished["counters"]["uav0"]["captures"]
    assert ground["run"]["status_valid"] and ground["images"]["total"] == sent > 0
    log = (runs[0].out / "logs" / "coverage_node.log").read_text()
    assert f"{sent} images" in log and "missed 0" in log

    # the aircraft's own log: its behaviour and that every setpoint stayed inside the guard
    topics = {"/uav0/odom", "/uav0/setpoint/velocity", "/uav0/controller/status", "/terrain/elevation",
              "/search/area", "/mission/events"}
    onboard = read_mcap(runs[1].out / "onboard.mcap", topics)
    phases = []
    for _, status in onboard["/uav0/controller/status"]:
        values = {kv.key: kv.value for kv in status.values}
        phase = values.get("link_phase")
        if not phases or phases[-1][0] != phase:
            phases.append((phase, float(values["stamp"])))
    names = [p for p, _ in phases]
    assert names[:4] == ["normal", "link_keep_route", "link_hold", "normal"], phases
    keep_start, hold_start, back = phases[1][1], phases[2][1], phases[3][1]
    assert keep_start >= cut["sim_before"] - 1.0
    assert 9.0 <= hold_start - keep_start <= 11.5  # link_keep_route_time 10 s (status every 1 s)
    hold_setpoints = [sp for _, sp in onboard["/uav0/setpoint/velocity"]
                      if hold_start + 0.05 < sp.header.stamp.sec + 1e-9 * sp.header.stamp.nanosec < back - 1.5]
    assert hold_setpoints and all(math.hypot(s.twist.linear.x, s.twist.linear.y) < 1e-6 for s in hold_setpoints)
    ground_events = [json.loads(m.data) for _, m in onboard["/mission/events"]]
    # once each: the ground is not lost before it was first heard (discovery across hosts takes seconds)
    assert [e["event"] for e in ground_events if e["event"].startswith("ground_link")] == [
        "ground_link_lost", "ground_link_restored"]

    (_, terrain_msg), = onboard["/terrain/elevation"]
    (_, area_msg), = onboard["/search/area"]
    grid, elevation = raster_from_msg(terrain_msg)
    fence = polygon_from_msg(area_msg.flight_area)
    h_min = float(area_msg.min_height_above_terrain)
    airborne = False
    for _, odom in onboard["/uav0/odom"]:
        p = odom.pose.pose.position
        height = p.z - float(grid.sample_bilinear(elevation, p.x, p.y))
        airborne = airborne or height >= h_min
        if airborne:
            assert height >= h_min - 0.5, (odom.header.stamp, height)
            assert _point_in_polygon(p.x, p.y, fence), (p.x, p.y)
    assert airborne


@pytest.mark.slow
@pytest.mark.timeout(1200)
def test_the_mission_ends_during_a_link_cut(tmp_path: Path, network) -> None:
    """The aircraft ends its mission while the link is down (at most 4x real time before the
    cut, 1x during it: the 60 s mission is over 8-25 s into a 35 s cut). Its simulator waits
    for the ground, its writers alive; once the link is back the ground takes every capture
    held, hears the simulator finish, and ends as a success with the gap closed."""
    duration, cut_at, cut_s = 60.0, 40.0, 35.0
    net = network("t13c", ["g", "a"], 14)
    runs = ground_and_onboard(tmp_path, net, _paced_mission(tmp_path), duration)
    cut = {}

    def at_up(runs: list[RoleRun]) -> dict[str, bool]:  # the mission is over, its simulator waits for the ground
        return {"waiting_in_cut": any(AWAITING_SIMULATOR_END in line for line in runs[1].lines)}

    run_roles(runs, timeout=900, during=_link_cut(net, cut_at, cut_s, cut, at_up))
    assert cut["sim_before"] < duration - 5.0 and cut["waiting_in_cut"], cut  # the end fell in the cut
    assert runs[0].result()["ok"] and runs[1].result()["ok"]
    assert runs[0].result()["reason"].startswith("every aircraft's simulator finished")
    ground = summary_of(runs[0].out)
    (gap,) = ground["link"]["gaps"]  # closed by the simulator's 'finished' event
    assert gap["uav_id"] == "uav0" and ground["link"]["open_at_end"] == []
    events = mission_events(runs[0].out / "mission.mcap")
    (finished,) = [e for e in events if e.get("source") == "sim_uav" and e["event"] == "finished"]
    sent = finished["counters"]["uav0"]["captures"]
    assert finished["t"] >= duration and sent >= duration / 2.0 - 1
    # every capture reached the ground's coverage, those taken during the cut too
    assert ground["images"]["total"] == sent
    assert "missed 0" in (runs[0].out / "logs" / "coverage_node.log").read_text()
    sim_log = (runs[1].out / "logs" / "sim_uav.log").read_text()
    assert "with captures the ground has not acknowledged (the ground link is lost)" in sim_log
    assert "the ground acknowledged every capture" in sim_log
