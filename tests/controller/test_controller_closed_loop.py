"""Closed loop: MPC (or the simple controller) + safety guard + the simulator's vehicle model.

Properties over random terrains (ridges, cliffs, dolines, hills) and start states: the
UAV never goes below h_min above the terrain, and every limit of the preset holds on
the recorded trajectory (finite differences of the poses) and on the setpoints.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sar_common.presets import uav_limits
from sar_common.safety import SafetyLimits

from mpc_controller.controller import MpcTrackingController
from mpc_controller.mpc import MpcConfig
from mpc_controller.route_tracking import Terrain
from mpc_controller.simple_controller import SimpleController

import controller_testlib as lib

pytestmark = pytest.mark.slow

H_MIN = 35.0
GRID = lib.grid_for(1000.0, 10.0)
PRESETS = ["matrice_210_v2", "mavic_2_enterprise_dual"]


@pytest.mark.parametrize("preset", PRESETS)
def test_flat_terrain_holds_goal_height_at_full_speed(preset):
    limits = uav_limits(preset)
    trace = lib.fly(MpcTrackingController(limits), lib.flat(GRID, 12.0), lib.straight_route(),
                    np.array([0.0, 0.0, 12.0 + 40.0]), 30.0)
    late = trace.t >= 20.0  # after the transient (climb from 40 m and acceleration from rest)
    h = trace.height_above_terrain
    assert h.min() >= H_MIN
    np.testing.assert_allclose(h[late], 55.0, atol=0.5)
    speed = np.hypot(trace.velocity[late, 0], trace.velocity[late, 1])
    assert speed.min() >= 0.99 * limits.horizontal_speed_max
    assert set(trace.modes) == {"mpc"}
    lib.assert_trace_within_limits(trace, limits)


@settings(max_examples=24, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**31 - 1), preset=st.sampled_from(PRESETS), curved=st.booleans(),
       height=st.floats(H_MIN + 5.0, 110.0), speed=st.floats(0.0, 1.0), lateral=st.floats(-5.0, 5.0),
       heading_error=st.floats(-0.35, 0.35))
def test_mpc_never_goes_below_min_height_and_respects_the_limits(seed, preset, curved, height, speed, lateral,
                                                                 heading_error):
    limits = uav_limits(preset)
    rng = np.random.default_rng(seed)
    terrain = lib.random_terrain(GRID, rng, features=4, x_range=(60.0, 260.0))
    route = lib.arc_route(max(80.0, 2.0 * limits.min_turn_radius), 1.2, lead=150.0) if curved \
        else lib.straight_route(start=(-150.0, 0.0))
    start_xy = route.point_at(20.0) + lateral * np.array([0.0, 1.0])
    z0 = float(terrain.height(start_xy[0], start_xy[1])) + height
    heading = float(route.heading_at(20.0)) + heading_error
    v0 = speed * limits.horizontal_speed_max * np.array([math.cos(heading), math.sin(heading), 0.0])
    controller = MpcTrackingController(limits)
    trace = lib.fly(controller, terrain, route, np.array([start_xy[0], start_xy[1], z0]), 20.0,
                    start_velocity=v0, start_yaw=heading)
    assert trace.height_above_terrain.min() >= H_MIN, (
        f"min height {trace.height_above_terrain.min():.2f} m; statuses {dict(controller.stats.statuses)}")
    lib.assert_trace_within_limits(trace, limits)
    assert trace.position[-1, 0] > trace.position[0, 0]  # it does make progress


@settings(max_examples=10, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**31 - 1), preset=st.sampled_from(PRESETS), height=st.floats(H_MIN + 5.0, 90.0))
def test_simple_controller_never_goes_below_min_height(seed, preset, height):
    limits = uav_limits(preset)
    terrain = lib.random_terrain(GRID, np.random.default_rng(seed), features=4, x_range=(60.0, 260.0))
    route = lib.straight_route(start=(-150.0, 0.0))
    z0 = float(terrain.height(-130.0, 0.0)) + height
    trace = lib.fly(SimpleController(limits), terrain, route, np.array([-130.0, 0.0, z0]), 20.0)
    assert trace.height_above_terrain.min() >= H_MIN
    lib.assert_trace_within_limits(trace, limits)


@pytest.mark.parametrize("preset", PRESETS)
def test_cliff_too_high_to_climb_triggers_the_guarded_fallback(preset):
    """A 400 m wall 80 m ahead: no plan can clear it within the horizon, so the MPC falls
    back to brake-and-climb; the guarded fallback stops short of the wall and never goes
    below h_min; once high enough the MPC flies again."""
    limits = uav_limits(preset)
    wall_x = 80.0
    terrain = lib.cliff(GRID, wall_x, 400.0)
    controller = MpcTrackingController(limits)
    trace = lib.fly(controller, terrain, lib.straight_route(start=(-100.0, 0.0)), np.array([0.0, 0.0, 55.0]), 60.0,
                    start_velocity=np.array([limits.horizontal_speed_max, 0.0, 0.0]))
    assert controller.stats.fallbacks > 0
    assert "fallback" in trace.modes
    assert trace.height_above_terrain.min() >= H_MIN
    # Before it is high enough it stays short of the wall.
    low = trace.position[:, 2] < 400.0 + H_MIN
    assert np.all(trace.position[low, 0] < wall_x)
    lib.assert_trace_within_limits(trace, limits)


def test_over_budget_solves_fall_back_and_the_fallback_is_guarded():
    limits = uav_limits("matrice_210_v2")
    controller = MpcTrackingController(limits, MpcConfig(solve_time_budget=1e-7))
    terrain = lib.ridge(GRID, 150.0, 60.0, 25.0)
    trace = lib.fly(controller, terrain, lib.straight_route(), np.array([0.0, 0.0, 45.0]), 20.0,
                    start_velocity=np.array([8.0, 0.0, -2.0]))
    assert set(trace.modes) == {"fallback"}
    assert controller.stats.statuses["over_budget"] == controller.stats.solves > 0
    assert controller.guard is not None and controller.guard.checks == len(trace.modes)
    assert trace.height_above_terrain.min() >= H_MIN
    assert np.hypot(*trace.velocity[-1, :2]) < 0.1  # braked
    lib.assert_trace_within_limits(trace, limits)


def test_tight_curve_slows_down_and_stays_on_the_route():
    limits = uav_limits("mavic_2_enterprise_dual")  # 30 deg/s: 15 m turn radius at full speed
    route = lib.arc_route(12.0, math.pi / 2, lead=120.0)
    controller = MpcTrackingController(limits)
    trace = lib.fly(controller, lib.flat(GRID), route, np.array([-110.0, 0.0, 55.0]), 35.0,
                    start_velocity=np.array([8.0, 0.0, 0.0]))
    lateral = np.array([abs(route.project(p[:2]).lateral_error) for p in trace.position])
    assert lateral.max() < 8.0
    s = np.array([route.project(p[:2]).s for p in trace.position])
    in_arc = (s > 125.0) & (s < 120.0 + 12.0 * math.pi / 2 - 5.0)
    speed = np.hypot(trace.velocity[:, 0], trace.velocity[:, 1])
    assert np.any(in_arc) and speed[in_arc].max() <= limits.yaw_rate_max * 12.0 * 1.15
    assert trace.height_above_terrain.min() >= H_MIN
    lib.assert_trace_within_limits(trace, limits)


def test_geofence_keeps_the_uav_inside():
    limits = uav_limits("matrice_210_v2")
    fence = np.array([[-200.0, -200.0], [300.0, -200.0], [300.0, 200.0], [-200.0, 200.0]])
    safety = SafetyLimits(H_MIN, math.inf, fence, margin=10.0)
    controller = MpcTrackingController(limits)
    trace = lib.fly(controller, lib.flat(GRID), lib.straight_route(), np.array([0.0, 0.0, 55.0]), 50.0,
                    safety=safety)
    assert trace.position[:, 0].max() <= 300.0
    assert controller.guard.counts["geofence"] + controller.guard.counts["geofence_brake"] > 0
    assert trace.height_above_terrain.min() >= H_MIN


def test_dem_from_a_geotiff_with_a_ridge(tmp_path):
    """A small EPSG:32633 GeoTIFF with a ridge, read with rasterio onto the ENU grid (through
    terrain_server.dem when it is there), flown over by the MPC."""
    import rasterio
    from pyproj import Transformer
    from rasterio.transform import Affine

    from sar_common.geodesy import GeoAnchor

    base, ridge_h = 300.0, 90.0
    lat, lon = 45.2368, 14.2031
    e0, n0 = Transformer.from_crs("EPSG:4326", "EPSG:32633", always_xy=True).transform(lon, lat)
    res, size = 10.0, 160
    west, north = e0 - 600.0, n0 + 800.0
    east = west + (np.arange(size) + 0.5) * res
    ridge_e = e0 + 250.0
    row = base + ridge_h * np.exp(-(((east - ridge_e) / 30.0) ** 2))
    dem = np.tile(row, (size, 1)).astype(np.float32)
    path = tmp_path / "ridge_32633.tif"
    with rasterio.open(path, "w", driver="GTiff", width=size, height=size, count=1, dtype="float32",
                       crs="EPSG:32633", transform=Affine(res, 0.0, west, 0.0, -res, north), nodata=-9999.0) as dst:
        dst.write(dem, 1)
    anchor = GeoAnchor(lat, lon, base)
    grid = lib.grid_for(500.0, 10.0)
    try:
        from terrain_server.dem import load_geotiff
        elevation = load_geotiff(path, anchor, grid)
    except ImportError:  # read it with rasterio directly
        x, y = grid.meshgrid()
        lat_g, lon_g, _ = anchor.to_geodetic(x.ravel(), y.ravel())
        ee, nn = Transformer.from_crs("EPSG:4326", "EPSG:32633", always_xy=True).transform(lon_g, lat_g)
        with rasterio.open(path) as src:
            vals = np.array([v[0] for v in src.sample(zip(ee, nn))])
        elevation = vals.reshape(grid.shape)
    terrain = Terrain(grid, elevation - anchor.altitude)  # map z: home ground at 0
    assert terrain.max_height == pytest.approx(ridge_h, abs=3.0)
    limits = uav_limits("matrice_210_v2")
    controller = MpcTrackingController(limits)
    trace = lib.fly(controller, terrain, lib.straight_route(start=(-300.0, 0.0)), np.array([0.0, 0.0, 55.0]),
                    40.0, start_velocity=np.array([10.0, 0.0, 0.0]))
    assert trace.position[-1, 0] > 300.0  # crossed the ridge (about x = 250 m)
    assert trace.height_above_terrain.min() >= H_MIN
    assert trace.position[:, 2].max() > ridge_h + H_MIN
    lib.assert_trace_within_limits(trace, limits)


def test_nan_state_gives_a_hover_setpoint():
    from mpc_controller.controller import VehicleState

    limits = uav_limits("matrice_210_v2")
    for controller in (MpcTrackingController(limits), SimpleController(limits)):
        controller.set_terrain(lib.flat(GRID))
        controller.set_route(lib.straight_route())
        cmd = controller.step(VehicleState(0.0, np.array([0.0, np.nan, 60.0]), np.zeros(3), 0.0), lib.DT)
        assert cmd.mode == "hover" and np.all(cmd.velocity == 0.0) and cmd.yaw_rate == 0.0
        cmd = controller.step(VehicleState(0.1, np.array([0.0, 0.0, 60.0]), np.array([np.inf, 0, 0]), 0.0), lib.DT)
        assert cmd.mode == "hover"
        cmd = controller.step(VehicleState(0.2, np.array([0.0, 0.0, 60.0]), np.zeros(3), 0.0), lib.DT)
        assert cmd.mode in ("mpc", "simple") and np.all(np.isfinite(cmd.velocity))
        assert controller.stats.hovers == 2


def test_take_off_from_the_ground_climbs_without_solving_then_the_mpc_flies():
    """From the ground (below the minimum height, where no plan exists) the controller climbs
    in mode take_off without a solve or a fallback, the guard's climb counted apart; from
    the first step at the minimum the MPC flies, and a later dip below it is no take-off."""
    from mpc_controller.controller import TAKE_OFF, VehicleState
    from mpc_controller.node_status import OK, WARN, level_and_message

    limits = uav_limits("matrice_210_v2")
    controller = MpcTrackingController(limits)
    ground = 12.0
    trace = lib.fly(controller, lib.flat(GRID, ground), lib.straight_route(), np.array([0.0, 0.0, ground]), 30.0)
    climbing = [m == TAKE_OFF for m in trace.modes]
    n = controller.stats.take_off_steps
    assert n > 0 and climbing == [True] * n + [False] * (len(climbing) - n)  # one phase, at the start
    agl_at_steps = trace.height_above_terrain[:-1]
    assert np.all(agl_at_steps[:n] < H_MIN) and agl_at_steps[n] >= H_MIN
    assert np.all(np.hypot(trace.setpoint[:n, 0], trace.setpoint[:n, 1]) < 1e-9)  # straight up
    assert controller.stats.fallbacks == 0 and controller.stats.solves > 0
    assert set(trace.modes[n:]) == {"mpc"}
    during = sum(len(notes) for notes in trace.interventions[:n])
    assert during > 0 and controller.stats.take_off_interventions == during
    assert controller.guard.total_interventions >= during
    lib.assert_trace_within_limits(trace, limits)
    # the status of a take-off step: OK while the guard only keeps it climbing
    dip = controller.step(VehicleState(30.0, np.array([0.0, 0.0, ground + 10.0]), np.zeros(3), 0.0), 0.1)
    assert dip.mode != TAKE_OFF  # below the minimum again, after it was above: no take-off
    assert level_and_message(dip)[0] == WARN  # the guard's brake and climb
    fresh = MpcTrackingController(limits)
    fresh.set_terrain(lib.flat(GRID, ground))
    fresh.set_route(lib.straight_route())
    first = fresh.step(VehicleState(0.0, np.array([0.0, 0.0, ground]), np.zeros(3), 0.0), 0.1)
    assert first.mode == TAKE_OFF and level_and_message(first) == (
        OK, "take_off (climbing to the minimum height above the terrain)")
