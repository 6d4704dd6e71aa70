"""The vehicle simulator's ground follows a given terrain (no network traffic: physics steps called directly)."""
import math

import numpy as np
import pytest

from mavlink_bridge.ground import TerrainGround, load_terrain, save_terrain
from mavlink_bridge.dialect import PX4_MAIN_AUTO
from sim_uav.px4_sim import SUB_LAND, VehicleSim
from sar_common.geodesy import GeoAnchor
from sar_common.grid import GridSpec
from sim_uav.kinematics import VehicleState

ANCHOR = GeoAnchor(45.2368, 14.2031, 100.0)
GRID = GridSpec(-100.0, -100.0, 1.0, 201, 201)  # cell centres -99.5 .. 100.5 m


def _slope() -> np.ndarray:
    """Terrain falling 0.1 m per m eastwards (map frame of ANCHOR, z relative to it)."""
    x = GRID.origin_x + GRID.resolution * (np.arange(GRID.width) + 0.5)
    return np.tile(-0.1 * x, (GRID.height, 1))


def _home() -> GeoAnchor:
    """5 m east of the anchor, on the ground there (as the harness places UAV 1)."""
    lat, lon, _ = ANCHOR.to_geodetic(5.0, 0.0, 0.0)
    return GeoAnchor(float(lat), float(lon), ANCHOR.altitude - 0.5)


def test_ground_is_the_terrain_in_the_home_frame(tmp_path) -> None:
    ground = load_terrain(save_terrain(tmp_path / "terrain.npz", GRID, _slope(), ANCHOR), _home())
    assert ground.height(0.0, 0.0) == pytest.approx(0.0, abs=0.01)
    assert ground.height(50.0, 20.0) == pytest.approx(-5.0, abs=0.01)  # map x 55: 5.5 m below the anchor
    nan = _slope()
    nan[:, 150:] = np.nan
    assert TerrainGround(GRID, nan, ANCHOR, _home()).height(80.0, 0.0) == -math.inf


def test_landing_where_the_terrain_is_below_home() -> None:
    ground = TerrainGround(GRID, _slope(), ANCHOR, _home())
    sim = VehicleSim(["udpin:127.0.0.1:14698"], home=_home(), start_height=2.0, ground=ground.height)
    try:
        sim.state = VehicleState(x=50.0, z=2.0)  # 7 m above the terrain there (-5 m)
        sim.hold_point = (50.0, 0.0, 2.0)
        sim._set_mode(PX4_MAIN_AUTO, SUB_LAND)
        t, lowest = 0.0, math.inf
        while sim.armed and t < 60.0:
            sim._physics(t)
            lowest = min(lowest, sim.state.z)
            t += sim.dt
        # it sank through the home altitude (the old flat ground) and landed on the terrain
        assert not sim.armed
        assert sim.state.z == pytest.approx(-5.0, abs=0.01)
        assert lowest >= -5.0 - 1e-9
        assert sim.ground_z(sim.state.x, sim.state.y) == pytest.approx(-5.0, abs=0.01)
    finally:
        sim.stop()
