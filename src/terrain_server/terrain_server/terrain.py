"""The terrain every other part of the stack sees: a map-frame elevation grid and its anchor.

``build_terrain`` puts the pieces together: the working grid around the scenario's flight
area, the elevation from a GeoTIFF DEM or the built-in karst terrain, and the anchor
altitude set to the ground at the home point as sampled on that grid, so that
``Terrain.height_at(0, 0) == 0`` (map ``z = AMSL - anchor.altitude``).
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from sar_common.geodesy import GeoAnchor
from sar_common.grid import GridSpec
from terrain_server.builtin_terrain import DEFAULT_RELIEF, HOME_ALTITUDE_AMSL, generate_karst_terrain
from terrain_server.dem import DEFAULT_MAX_MISSING_FRACTION, DemError, read_geotiff
from terrain_server.scenario import Scenario, default_scenario_path, domain_mask, load_scenario, prior_density, working_grid

DEFAULT_RESOLUTION = 5.0  # [m]
DEFAULT_MARGIN = 150.0    # [m] around the flight area: room for camera footprints beyond it


@dataclass(frozen=True, eq=False)
class Terrain:
    grid: GridSpec
    elevation: np.ndarray   # (height, width) map-frame z [m]
    anchor: GeoAnchor       # altitude: ground AMSL at the home point
    source: str             # human-readable origin of the data

    def __post_init__(self) -> None:
        if self.elevation.shape != self.grid.shape:
            raise ValueError(f"elevation shape {self.elevation.shape} != grid shape {self.grid.shape}")
        if not np.isfinite(self.elevation).all():
            raise ValueError("terrain elevation must be finite everywhere on its grid")

    def height_at(self, x: np.ndarray | float, y: np.ndarray | float) -> np.ndarray:
        """Map-frame terrain z at ENU points (bilinear); NaN outside the grid or for non-finite input."""
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        x, y = np.broadcast_arrays(x, y)
        ok = np.isfinite(x) & np.isfinite(y) & self.grid.contains(x, y)
        out = np.full(x.shape, np.nan)
        if ok.any():
            out[ok] = self.grid.sample_bilinear(self.elevation, x[ok], y[ok])
        return out

    @property
    def amsl(self) -> np.ndarray:
        """Elevation above mean sea level (the DEM datum) [m]."""
        return self.elevation + self.anchor.altitude

    def relief(self, mask: np.ndarray | None = None) -> float:
        """Max minus min elevation over the grid or over ``mask`` [m]."""
        values = self.elevation if mask is None else self.elevation[mask]
        return float(values.max() - values.min()) if values.size else 0.0


def build_terrain(
    scenario: Scenario,
    dem_path: str | None,
    resolution: float = DEFAULT_RESOLUTION,
    seed: int = 0,
    *,
    margin: float = DEFAULT_MARGIN,
    relief: float = DEFAULT_RELIEF,
    max_missing_fraction: float = DEFAULT_MAX_MISSING_FRACTION,
) -> Terrain:
    """Terrain for a scenario: from the GeoTIFF at ``dem_path``, or built in when it is None/''.

    Raises :class:`~terrain_server.dem.DemError` for unusable DEMs (including a home point
    without data) and :class:`~terrain_server.scenario.ScenarioError` for bad geometry.
    """
    grid = working_grid(scenario, resolution, margin)
    if dem_path:
        # The ENU plane sits at the anchor's altitude (1 km up, distances grow by 1.6e-4):
        # find the home ground first so that the grid is projected with the published anchor.
        around_home = GridSpec(-1.5 * resolution, -1.5 * resolution, resolution, 3, 3)
        try:
            near = read_geotiff(dem_path, scenario.anchor, around_home, max_missing_fraction=1.0)[0]
        except DemError as exc:
            if "does not overlap" in str(exc) or "no valid elevation" in str(exc) or "all nodata" in str(exc):
                raise DemError(f"DEM {dem_path} has no elevation at the home point: {exc}") from None
            raise
        first = GeoAnchor(scenario.anchor.latitude, scenario.anchor.longitude,
                          float(around_home.sample_bilinear(near, 0.0, 0.0)))
        amsl, info = read_geotiff(
            dem_path, first, grid,
            required=_flight_cells(scenario, grid),
            max_missing_fraction=max_missing_fraction,
        )
        home = float(grid.sample_bilinear(amsl, 0.0, 0.0))  # differs from first.altitude by millimetres
        anchor = GeoAnchor(scenario.anchor.latitude, scenario.anchor.longitude, home)
        return Terrain(grid, amsl - home, anchor, info.describe())
    base = scenario.home_altitude_amsl if scenario.home_altitude_amsl is not None else HOME_ALTITUDE_AMSL
    z = generate_karst_terrain(grid, seed, relief)
    home_z = float(grid.sample_bilinear(z, 0.0, 0.0))
    anchor = GeoAnchor(scenario.anchor.latitude, scenario.anchor.longitude, float(base))
    source = f"built-in karst terrain (seed {seed}, relief {relief:g} m, home ground {base:g} m AMSL)"
    return Terrain(grid, z - home_z, anchor, source)


@dataclass(frozen=True)
class SearchWorld:
    """What the terrain server publishes: the terrain, the scenario anchored on it, the
    search domain and the prior on the terrain's grid."""

    terrain: Terrain
    scenario: Scenario      # with the terrain's anchor
    domain: np.ndarray      # bool, flight area minus no-fly zones
    prior: np.ndarray       # [1/m^2] zones' densities, 0 elsewhere in the domain, NaN outside it


def build_search_world(scenario_path: str, dem_path: str, resolution: float = DEFAULT_RESOLUTION, seed: int = 0,
                       **terrain_options: float) -> SearchWorld:
    """The terrain server's world from its parameters ('' paths: the defaults);
    ``terrain_options`` are :func:`build_terrain`'s keywords (margin, relief, ...)."""
    scenario = load_scenario(scenario_path or default_scenario_path())
    terrain = build_terrain(scenario, dem_path or None, resolution, seed, **terrain_options)
    scenario = scenario.with_anchor(terrain.anchor)
    domain = domain_mask(scenario, terrain.grid)
    prior = np.where(domain, prior_density(scenario, terrain.grid), np.nan)
    return SearchWorld(terrain, scenario, domain, prior)


def _flight_cells(scenario: Scenario, grid: GridSpec) -> np.ndarray:
    """Cells inside the flight area, no-fly zones included (the ground under them matters too)."""
    return domain_mask(replace(scenario, no_fly_zones=()), grid)
