"""The vehicle simulator's ground: a terrain raster around its home (pure: numpy only).

The mission harness writes the terrain server's elevation (map frame: ENU around the
search area's anchor, z relative to the anchor's altitude) to an ``.npz``
(:func:`save_terrain`); ``mavlink_vehicle_sim --terrain FILE`` flies over it, so its
ground is the mission's terrain, not a plane at the home altitude.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from sar_common.geodesy import GeoAnchor
from sar_common.grid import GridSpec


def save_terrain(path: Path, grid: GridSpec, elevation: np.ndarray, anchor: GeoAnchor) -> Path:
    """Write ``elevation`` [m above the anchor] on ``grid`` (map frame of ``anchor``)."""
    if elevation.shape != grid.shape:
        raise ValueError(f"elevation shape {elevation.shape} does not match grid shape {grid.shape}")
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, origin=np.array([grid.origin_x, grid.origin_y]), resolution=np.array(grid.resolution),
             elevation=np.asarray(elevation, dtype=np.float32),
             anchor=np.array([anchor.latitude, anchor.longitude, anchor.altitude]))
    return path


class TerrainGround:
    """Ground height [m] in the ENU frame of ``home`` (z 0 at the home altitude) from a
    terrain raster in the frame of ``anchor``; -inf where the terrain has no data."""

    def __init__(self, grid: GridSpec, elevation: np.ndarray, anchor: GeoAnchor, home: GeoAnchor) -> None:
        if elevation.shape != grid.shape:
            raise ValueError(f"elevation shape {elevation.shape} does not match grid shape {grid.shape}")
        self.grid, self.elevation = grid, np.asarray(elevation, dtype=float)
        dx, dy, _ = anchor.to_enu(home.latitude, home.longitude)
        self._dx, self._dy = float(dx), float(dy)          # home in the anchor's frame
        self._dz = home.altitude - anchor.altitude

    def height(self, x: float, y: float) -> float:
        h = float(self.grid.sample_bilinear(self.elevation, x + self._dx, y + self._dy)) - self._dz
        return h if math.isfinite(h) else -math.inf

    def at_anchor_frame(self, x: float, y: float) -> float:
        """Terrain [m above the anchor] at map point (x, y)."""
        return float(self.grid.sample_bilinear(self.elevation, x, y))


def load_terrain(path: str | Path, home: GeoAnchor) -> TerrainGround:
    """The ground of a vehicle with ``home`` from a :func:`save_terrain` file."""
    with np.load(path) as data:
        ox, oy = (float(v) for v in data["origin"])
        elevation = np.asarray(data["elevation"], dtype=float)
        anchor = GeoAnchor(*(float(v) for v in data["anchor"]))
        grid = GridSpec(ox, oy, float(data["resolution"]), elevation.shape[1], elevation.shape[0])
    return TerrainGround(grid, elevation, anchor, home)
