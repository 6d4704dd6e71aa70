"""The lawnmower baseline in the closed loop: the default scenario over real DDS with the MPC
and the safety guard (every node in its own process, through the harness), the recording
read back with rosbags; and the in-process core loop, which the planner study flies,
against it."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import shapely
from shapely.geometry import Polygon

from hedac_planner.lawnmower import LawnmowerSurvey
from sar_mission.core_loop import run_core_loop
from sar_mission.mission_config import default_mission_path, load_mission

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "mission"))
from test_closed_loop import read_topic  # noqa: E402  (rosbags, an independent reader)

MISSION_S = 300.0
IN_ZONES = 0.8           # share of the distance flown inside the zones after reaching the first
WINDOW_S = 20.0          # eta must rise in every window of this length after the transit
MIN_WINDOW_DISTANCE = 100.0  # [m] flown in every window after the transit (no stall): 5 m/s
ETA_AFTER_MISSION = 0.05     # stated lower bound for 300 s (the core loop gives about 0.08)
GEOFENCE_INTERVENTIONS = ("guard_geofence", "guard_geofence_brake", "guard_geofence_return")


def lawnmower_config():
    config = load_mission(default_mission_path())
    config.planner = "lawnmower"
    config.controller = "mpc"
    config.end_sim_time = MISSION_S
    config.end_eta_target = 1.0
    return config


def stamp(msg) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


@pytest.mark.slow
def test_lawnmower_covers_the_zones_over_dds(tmp_path, ros_domain) -> None:
    from sar_mission.harness import run_mission

    config = lawnmower_config()
    result = run_mission(config, tmp_path / "run", domain_id=ros_domain, progress=False)
    assert result.ok, result.reason
    assert result.summary["violation_count"] == 0, result.summary.get("violations")
    mcap = tmp_path / "run" / "mission.mcap"

    (_, area), *_ = read_topic(mcap, "/search/area")
    zones = shapely.union_all([Polygon([(p.x, p.y) for p in z.polygon.points]) for z in area.zones])
    assert len(area.zones) == 3 and zones.area > 1e6
    odometry = read_topic(mcap, "/uav0/odom")
    t = np.array([stamp(m) for _, m in odometry])
    xy = np.array([(m.pose.pose.position.x, m.pose.pose.position.y) for _, m in odometry])
    inside = shapely.contains_xy(zones, xy[:, 0], xy[:, 1])
    first = int(np.argmax(inside))
    assert inside[first] and t[first] < 60.0, "the first zone is next to home"
    steps = np.hypot(*np.diff(xy[first:], axis=0).T)
    mid = 0.5 * (xy[first:-1] + xy[first + 1:])
    in_zone = shapely.contains_xy(zones, mid[:, 0], mid[:, 1])
    share = steps[in_zone].sum() / steps.sum()
    assert share >= IN_ZONES, f"{share:.2f} of the distance after the first zone inside the zones"
    # No stall: every window after the transit flies a good distance.
    cum = np.concatenate([[0.0], np.cumsum(steps)])
    for t0 in np.arange(t[first], MISSION_S - WINDOW_S, WINDOW_S):
        flown = np.interp(t0 + WINDOW_S, t[first:], cum) - np.interp(t0, t[first:], cum)
        assert flown >= MIN_WINDOW_DISTANCE, f"{flown:.0f} m flown in [{t0:.0f}, {t0 + WINDOW_S:.0f}] s"

    status = read_topic(mcap, "/search/status")
    ts = np.array([stamp(m) for _, m in status])
    eta = np.array([m.eta for _, m in status])
    for t0 in np.arange(t[first], MISSION_S - WINDOW_S, WINDOW_S):
        before, after = np.interp(t0, ts, eta), np.interp(t0 + WINDOW_S, ts, eta)
        assert after > before, f"eta did not rise in [{t0:.0f}, {t0 + WINDOW_S:.0f}] s: {before:.4f} -> {after:.4f}"
    assert eta[-1] >= ETA_AFTER_MISSION

    # The guard never had to hold the UAV at the fence; the planner skipped nothing.
    (_, last), *_ = read_topic(mcap, "/uav0/controller/status")[-1:]
    values = {kv.key: kv.value for kv in last.values}
    assert all(int(values[k]) == 0 for k in GEOFENCE_INTERVENTIONS), values
    planner_log = (tmp_path / "run" / "logs" / "planner.log").read_text(errors="replace")
    assert "survey laid out over 3 zone(s)" in planner_log
    assert "not reached in time" not in planner_log

    # The core loop (what bench/compare_planners.py flies) computes what the graph computes.
    loop = run_core_loop(config, MISSION_S)
    graph_eta = {round(float(a), 6): float(b) for a, b in zip(ts, eta)}
    assert len(loop.eta_samples) == loop.images > 100
    for tc, e in loop.eta_samples:
        assert graph_eta[round(tc, 6)] == pytest.approx(e, rel=0.0, abs=1e-9), f"eta at t = {tc} s"


def test_core_loop_flies_the_lawnmower_over_the_zones() -> None:
    """Without DDS: the same survey from the scenario, eta rising once the zones are reached."""
    config = lawnmower_config()
    result = run_core_loop(config, 120.0)
    assert result.images == 60
    etas = np.array([e for _, e in result.eta_samples])
    times = np.array([t for t, _ in result.eta_samples])
    late = etas[times >= 40.0]
    assert late[0] > 0.0 and np.all(np.diff(late[::5]) > 0.0)
    assert result.distance_flown["uav0"] > 900.0  # 10 m/s once at height, turns included
    assert result.min_height_above_terrain["uav0"] >= result.limits["min_height_above_terrain"] - 0.35


def test_survey_of_the_default_scenario_is_the_zones() -> None:
    """The default scenario's survey: 3 zones of Table 5, lines at the X5S spacing at 55 m."""
    from terrain_server.terrain import build_search_world

    world = build_search_world("", "", 5.0, 1)
    s = world.scenario
    survey = LawnmowerSurvey(["uav0"], [55.74], [10.0], s.flight_area, list(s.no_fly_zones),
                             [z.polygon for z in s.zones], 5.0, clearance=10.0)
    path = survey.waypoints["uav0"]
    zones = shapely.union_all([Polygon(z.polygon) for z in s.zones])
    line = shapely.LineString(path)
    assert line.intersection(zones.buffer(1.0)).length / line.length > 0.9
    # About zones' area / spacing of lines (1.52 km^2 / 55.7 m = 27 km), not the flight area's (39.9 km).
    assert 25e3 < line.length < 34e3
    assert np.hypot(*path[0]) < 150.0  # starts next to home
