"""Parameters of the terrain_server node (no rclpy): where the terrain and the scenario come
from and the working grid. All are read-only: the world is built once, at start."""
from __future__ import annotations

from dataclasses import dataclass, field

from sar_common.parameters import param

from terrain_server.builtin_terrain import DEFAULT_RELIEF
from terrain_server.dem import DEFAULT_MAX_MISSING_FRACTION
from terrain_server.terrain import DEFAULT_MARGIN, DEFAULT_RESOLUTION


@dataclass(frozen=True)
class TerrainServerConfig:
    dem_path: str = field(default="", metadata=param(
        "GeoTIFF DEM in any CRS; '' = built-in karst terrain", read_only=True))
    scenario_path: str = field(default="", metadata=param(
        "scenario GeoJSON (zones, flight area, home); '' = the paper's default", read_only=True))
    resolution: float = field(default=DEFAULT_RESOLUTION, metadata=param(
        "working grid cell size [m]", min_value=0.5, max_value=100.0, read_only=True))
    margin: float = field(default=DEFAULT_MARGIN, metadata=param(
        "grid margin around the flight area [m]", min_value=0.0, max_value=5000.0, read_only=True))
    seed: int = field(default=0, metadata=param(
        "seed of the built-in terrain", min_value=0, max_value=2**62, read_only=True))
    builtin_relief: float = field(default=DEFAULT_RELIEF, metadata=param(
        "relief of the built-in terrain [m]", min_value=10.0, max_value=3000.0, read_only=True))
    max_missing_fraction: float = field(default=DEFAULT_MAX_MISSING_FRACTION, metadata=param(
        "largest share of the flight area a DEM may lack (filled by interpolation)",
        min_value=0.0, max_value=1.0, read_only=True))
