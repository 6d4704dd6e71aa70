"""Built-in karst terrain: deterministic, grid independent and realistic for Ucka (its speed: bench/bench_terrain.py)."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from sar_common.grid import GridSpec
from terrain_server.builtin_terrain import HOME_ALTITUDE_AMSL, generate_karst_terrain
from terrain_server.scenario import default_scenario_path, domain_mask, load_scenario, working_grid
from terrain_server.terrain import build_terrain


@pytest.fixture(scope="module")
def paper():
    scenario = load_scenario(default_scenario_path())
    grid = working_grid(scenario, 5.0, 150.0)
    return scenario, grid, generate_karst_terrain(grid, seed=0)


def closed_depressions(z: np.ndarray, resolution: float, min_depth: float = 2.0) -> list[tuple[int, int, float]]:
    """Local minima enclosed by a ring (radius 20 to 120 m) that is everywhere >= min_depth higher.

    Any path out of such a ring climbs at least min_depth: the minimum lies in a closed
    depression at least that deep. Returns (row, col, depth at the best ring).
    """
    minima = np.argwhere(z == ndimage.minimum_filter(z, size=5))
    angles = np.linspace(0.0, 2.0 * np.pi, 72, endpoint=False)
    radii = np.arange(20.0, 121.0, 10.0) / resolution
    pad = int(np.ceil(radii[-1])) + 1
    found = []
    for r, c in minima:
        if r < pad or c < pad or r >= z.shape[0] - pad or c >= z.shape[1] - pad:
            continue
        best = max(
            z[np.round(r + k * np.sin(angles)).astype(int), np.round(c + k * np.cos(angles)).astype(int)].min()
            for k in radii
        ) - z[r, c]
        if best >= min_depth:
            found.append((int(r), int(c), float(best)))
    return found


def test_deterministic_per_seed(paper):
    _, grid, z0 = paper
    again = generate_karst_terrain(grid, seed=0)
    assert np.array_equal(z0, again)
    other = generate_karst_terrain(grid, seed=1)
    assert not np.allclose(z0, other)
    assert np.abs(z0 - other).max() > 20.0


def test_same_ground_on_any_grid(paper):
    _, grid, z0 = paper
    # A sub-grid sharing cell centres sees the same heights (the terrain lives in the world frame).
    sub = GridSpec(grid.origin_x + 400.0, grid.origin_y + 300.0, grid.resolution, 120, 90)
    z_sub = generate_karst_terrain(sub, seed=0)
    np.testing.assert_allclose(z_sub, z0[60:150, 80:200], atol=1e-4)


def test_generates_a_2km_square():
    """A grid of the default scenario's size; its CPU time is bench/bench_terrain.py's."""
    z = generate_karst_terrain(GridSpec(-1000.0, -1000.0, 5.0, 400, 400), seed=3)
    assert z.shape == (400, 400) and np.isfinite(z).all()


def test_relief_and_slopes_are_mountainous(paper):
    scenario, grid, z = paper
    relief = z.max() - z.min()
    assert 150.0 <= relief <= 600.0, relief
    domain = domain_mask(scenario, grid)
    assert 100.0 <= z[domain].max() - z[domain].min() <= 600.0
    gy, gx = np.gradient(z, grid.resolution)
    slope = np.degrees(np.arctan(np.hypot(gx, gy)))
    assert 10.0 < np.median(slope) < 35.0  # steep karst flanks, not a plain nor a wall
    assert np.percentile(slope, 99) > 35.0


def test_dolines_are_present(paper):
    scenario, grid, z = paper
    found = closed_depressions(z, grid.resolution)
    area_km2 = grid.width * grid.height * grid.cell_area / 1e6
    assert len(found) >= 5 * area_km2, (len(found), area_km2)  # karst: many closed depressions
    depths = np.array([d for *_, d in found])
    # Dolines of a few to ~20 m (a doline in a larger basin can read deeper).
    assert 3.0 <= np.median(depths) <= 20.0 and np.percentile(depths, 90) <= 25.0
    # A doline-free surface of the same kind has none: the count measures the dolines.
    smooth = ndimage.gaussian_filter(z, 12.0)
    assert len(closed_depressions(smooth, grid.resolution)) < len(found) / 3


def test_home_is_the_high_point(paper):
    scenario, grid, z = paper
    x, y = grid.meshgrid()
    r = np.hypot(x, y)
    assert grid.sample_bilinear(z, 0.0, 0.0) == pytest.approx(0.0, abs=0.2)
    assert z[r > 10.0].max() < 0.0
    assert z[(r > 100.0) & (r < 300.0)].max() < -2.0


def test_build_terrain_builtin(paper):
    scenario, grid, z = paper
    terrain = build_terrain(scenario, None, 5.0, seed=0)
    assert terrain.grid == grid
    assert terrain.anchor.altitude == scenario.home_altitude_amsl == 1180.0
    assert 1100.0 <= HOME_ALTITUDE_AMSL <= 1300.0
    assert terrain.height_at(0.0, 0.0) == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_allclose(terrain.elevation - terrain.elevation[0, 0], z - z[0, 0], atol=1e-9)
    pts = terrain.height_at(np.array([0.0, 1e6, np.nan, 50.0]), np.array([0.0, 0.0, 0.0, np.inf]))
    assert pts[0] == pytest.approx(0.0) and np.isnan(pts[1:]).all()
    assert "built-in" in terrain.source


def test_bad_arguments():
    grid = GridSpec(0.0, 0.0, 5.0, 10, 10)
    with pytest.raises(ValueError, match="relief"):
        generate_karst_terrain(grid, 0, relief=-5.0)
    with pytest.raises(ValueError, match="seed"):
        generate_karst_terrain(grid, -1)
