"""The terrain_server node as a separate process: latched topics and the GetHeight service,
compared with the pure-Python terrain; clean SIGTERM; clear failure on bad input."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import rasterio
from affine import Affine
from sar_interfaces.msg import RasterField, SearchArea
from sar_interfaces.srv import GetHeight

from ros_testlib import RosSession
from sar_common import names
from sar_common.ros.conversions import polygon_from_msg, raster_from_msg
from sar_common.ros.qos import LATCHED
from terrain_server.scenario import default_scenario_path, domain_mask, load_scenario
from terrain_server.terrain import build_terrain

def from_origin(west: float, north: float, xsize: float, ysize: float) -> Affine:
    """North-up geotransform (rasterio's helper, without its deprecated operator)."""
    return Affine(xsize, 0.0, west, 0.0, -ysize, north)


REPO = Path(__file__).resolve().parents[2]
EXECUTABLE = REPO / "ros2_ws" / "install" / "terrain_server" / "lib" / "terrain_server" / "terrain_server"
TABLE5 = {"A": 432_734.0, "B": 470_233.0, "C": 613_709.0}


def start_node(domain: int, params: dict[str, object], log_path: Path) -> subprocess.Popen:
    cmd = [str(EXECUTABLE)] if EXECUTABLE.exists() else [sys.executable, "-m", "terrain_server.terrain_server_node"]
    cmd += ["--ros-args"]
    for key, value in params.items():
        cmd += ["-p", f"{key}:={value}"]
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    log = open(log_path, "w")
    try:
        return subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT)
    finally:
        log.close()


def stop(proc: subprocess.Popen) -> int:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            return proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
            return -9
    return proc.returncode


def plane_dem(path: Path) -> Path:
    """A 1" EPSG:4326 DEM over the default scenario: z = 900 m + a tilt."""
    lat0, lon0, d = 45.2368, 14.2031, 1.0 / 3600.0
    west, north = lon0 - 80 * d, lat0 + 30 * d
    lon, lat = np.meshgrid(west + (np.arange(160) + 0.5) * d, north - (np.arange(120) + 0.5) * d)
    z = (900.0 + 4000.0 * (lat - lat0) + 2500.0 * (lon - lon0)).astype(np.float32)
    with rasterio.open(path, "w", driver="GTiff", width=160, height=120, count=1, dtype="float32",
                       crs="EPSG:4326", transform=from_origin(west, north, d, d)) as ds:
        ds.write(z, 1)
    return path


@pytest.mark.parametrize("use_dem", [False, True], ids=["builtin", "geotiff"])
def test_node_serves_terrain_area_prior_and_heights(tmp_path, ros_domain, use_dem):
    params: dict[str, object] = {"resolution": 10.0, "seed": 7}
    dem = str(plane_dem(tmp_path / "plane.tif")) if use_dem else None
    if dem:
        params["dem_path"] = dem
    log_path = tmp_path / "node.log"
    proc = start_node(ros_domain, params, log_path)
    session = RosSession(ros_domain, "terrain_test_client")
    try:
        node, executor = session.node, session.executor
        session.watch(proc, log_path)
        got: dict[str, object] = {}
        node.create_subscription(RasterField, names.TERRAIN_ELEVATION, lambda m: got.setdefault("elevation", m), LATCHED)
        node.create_subscription(RasterField, names.PRIOR_DENSITY, lambda m: got.setdefault("prior", m), LATCHED)
        node.create_subscription(SearchArea, names.SEARCH_AREA, lambda m: got.setdefault("area", m), LATCHED)
        session.spin_until(lambda: len(got) == 3, 30.0, f"the latched terrain, prior and area (got {sorted(got)})")

        # The same terrain, computed here without ROS.
        scenario = load_scenario(default_scenario_path())
        terrain = build_terrain(scenario, dem, 10.0, seed=7)
        grid, elevation = raster_from_msg(got["elevation"])
        assert got["elevation"].field_name == "elevation" and got["elevation"].units == "m"
        assert grid == terrain.grid
        np.testing.assert_allclose(elevation, terrain.elevation, atol=1e-3)
        assert got["elevation"].anchor.altitude == pytest.approx(terrain.anchor.altitude, abs=1e-9)
        assert got["elevation"].header.frame_id == names.MAP_FRAME

        area: SearchArea = got["area"]
        assert [z.name for z in area.zones] == ["A", "B", "C"]
        for zone in area.zones:
            assert zone.area == pytest.approx(TABLE5[zone.name], rel=0.005)
        assert area.min_height_above_terrain == 35.0
        assert area.anchor.latitude == 45.2368 and area.anchor.altitude == pytest.approx(terrain.anchor.altitude)
        rebased = scenario.with_anchor(terrain.anchor)
        np.testing.assert_allclose(polygon_from_msg(area.flight_area), rebased.flight_area, atol=1e-3)

        prior_grid, prior = raster_from_msg(got["prior"])
        assert got["prior"].field_name == "prior" and got["prior"].units == "1/m^2"
        domain_cells = domain_mask(rebased, prior_grid)
        assert np.array_equal(np.isfinite(prior), domain_cells)
        assert np.nansum(prior.astype(np.float64)) * prior_grid.cell_area == pytest.approx(1.0, abs=1e-5)

        client = node.create_client(GetHeight, names.GET_HEIGHT)
        assert client.wait_for_service(timeout_sec=15.0), log_path.read_text()
        rng = np.random.default_rng(1)
        x0, x1, y0, y1 = terrain.grid.extent
        xs = np.concatenate([rng.uniform(x0, x1, 200), [0.0, x1 + 50.0, np.nan, 10.0]])
        ys = np.concatenate([rng.uniform(y0, y1, 200), [0.0, 0.0, 5.0, np.inf]])
        request = GetHeight.Request(x=xs.tolist(), y=ys.tolist())
        future = client.call_async(request)
        executor.spin_until_future_complete(future, timeout_sec=15.0)
        response = future.result()
        assert response is not None, "no GetHeight answer"
        z = np.array(response.elevation)
        valid = np.array(response.valid)
        assert len(z) == len(xs) and len(valid) == len(xs)
        np.testing.assert_allclose(z[:201], terrain.height_at(xs[:201], ys[:201]), atol=1e-9)
        assert z[200] == pytest.approx(0.0, abs=1e-9)  # the home point
        assert valid[:201].all() and not valid[201:].any() and np.isnan(z[201:]).all()
        assert "3 of 204 points invalid" in response.message

        mismatched = client.call_async(GetHeight.Request(x=[1.0, 2.0], y=[1.0]))
        executor.spin_until_future_complete(mismatched, timeout_sec=15.0)
        assert "x has 2 values but y has 1" in mismatched.result().message
        assert proc.poll() is None  # bad requests do not take the server down
    finally:
        session.close()
        code = stop(proc)
    assert code == 0, f"SIGTERM gave exit status {code}:\n{log_path.read_text()}"
    log = log_path.read_text()
    assert f"zone A: area {rebased.zone('A').area:,.0f} m^2" in log
    assert ("GeoTIFF" if use_dem else "built-in karst terrain (seed 7") in log


@pytest.mark.parametrize(
    "param, make, message",
    [
        ("dem_path", lambda p: (p.write_text("not a raster"), p)[1], "not a readable GeoTIFF"),
        ("scenario_path", lambda p: p, "does not exist"),
    ],
    ids=["bad-dem", "missing-scenario"],
)
def test_node_exits_nonzero_with_clear_error(tmp_path, ros_domain, param, make, message):
    target = make(tmp_path / "input.tif")
    log_path = tmp_path / "node.log"
    proc = start_node(ros_domain, {param: str(target), "resolution": 10.0}, log_path)
    try:
        code = proc.wait(timeout=30)
    finally:
        stop(proc)
    log = log_path.read_text()
    assert code == 1, log
    assert "cannot start" in log and message in log
