"""Regular ENU grids: the raster convention shared by terrain, coverage and planner.

Arrays have shape ``(height, width)``; row 0 is the southern edge and column 0 the
western edge, so ``array[row, col]`` is the cell whose centre is
``(origin_x + (col + 0.5) * resolution, origin_y + (row + 0.5) * resolution)``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

_SCALARS = frozenset({float, int, np.float64})  # point queries that take the scalar path


@dataclass(frozen=True)
class GridSpec:
    """Geometry of a regular grid in the local ENU frame (metres)."""

    origin_x: float
    origin_y: float
    resolution: float
    width: int
    height: int

    def __post_init__(self) -> None:
        if not (np.isfinite(self.origin_x) and np.isfinite(self.origin_y)):
            raise ValueError("grid origin must be finite")
        if not (self.resolution > 0 and np.isfinite(self.resolution)):
            raise ValueError(f"grid resolution must be positive, got {self.resolution}")
        if self.width < 1 or self.height < 1:
            raise ValueError(f"grid must have at least one cell, got {self.width} x {self.height}")

    @property
    def shape(self) -> tuple[int, int]:
        return (self.height, self.width)

    @property
    def cell_area(self) -> float:
        return self.resolution * self.resolution

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) of the outer cell edges."""
        return (
            self.origin_x,
            self.origin_x + self.width * self.resolution,
            self.origin_y,
            self.origin_y + self.height * self.resolution,
        )

    def x_centers(self) -> np.ndarray:
        return self.origin_x + (np.arange(self.width) + 0.5) * self.resolution

    def y_centers(self) -> np.ndarray:
        return self.origin_y + (np.arange(self.height) + 0.5) * self.resolution

    def meshgrid(self) -> tuple[np.ndarray, np.ndarray]:
        """Cell-centre coordinates X, Y, each of shape ``(height, width)``."""
        return np.meshgrid(self.x_centers(), self.y_centers())

    def contains(self, x: np.ndarray | float, y: np.ndarray | float) -> np.ndarray:
        x_min, x_max, y_min, y_max = self.extent
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        return (x >= x_min) & (x <= x_max) & (y >= y_min) & (y <= y_max)

    def fractional_index(self, x: np.ndarray | float, y: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """Continuous (row, col) coordinates of points, with cell centres at integers."""
        col = (np.asarray(x, dtype=float) - self.origin_x) / self.resolution - 0.5
        row = (np.asarray(y, dtype=float) - self.origin_y) / self.resolution - 0.5
        return row, col

    def cell_index(self, x: np.ndarray | float, y: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """Integer (row, col) of the cells holding the points, clipped to the grid."""
        row, col = self.fractional_index(x, y)
        return (
            np.clip(np.floor(row + 0.5).astype(int), 0, self.height - 1),
            np.clip(np.floor(col + 0.5).astype(int), 0, self.width - 1),
        )

    def sample_bilinear(self, values: np.ndarray, x: np.ndarray | float, y: np.ndarray | float) -> np.ndarray:
        """Bilinear interpolation of a ``(height, width)`` array at points; edges are clamped.

        NaN cells propagate to the points that touch them.
        """
        if values.shape != self.shape:
            raise ValueError(f"array shape {values.shape} does not match grid shape {self.shape}")
        if type(x) in _SCALARS and type(y) in _SCALARS and math.isfinite(x) and math.isfinite(y):
            return self._sample_point(values, float(x), float(y))
        height, width = self.shape
        row, col = self.fractional_index(x, y)
        row = np.clip(row, 0.0, height - 1.0)
        col = np.clip(col, 0.0, width - 1.0)
        with np.errstate(invalid="ignore"):  # NaN coordinates: refused below
            r0 = np.minimum(np.floor(row).astype(int), max(height - 2, 0))
            c0 = np.minimum(np.floor(col).astype(int), max(width - 2, 0))
        if r0.size and (r0.min() < 0 or c0.min() < 0):
            raise IndexError("sample_bilinear: non-finite point coordinates")
        fr = row - r0
        fc = col - c0
        # The four corners gathered from the flat array (a fancy 2-D index costs twice as
        # much); the same products in the same order as the textbook formula.
        i00 = r0 * width
        i00 += c0
        i01 = i00 + 1 if width > 1 else i00
        i10 = i00 + width if height > 1 else i00
        i11 = i10 + 1 if width > 1 else i10
        flat = values.ravel()
        one_minus_fr, one_minus_fc = 1 - fr, 1 - fc
        return (
            flat.take(i00) * one_minus_fr * one_minus_fc
            + flat.take(i01) * one_minus_fr * fc
            + flat.take(i10) * fr * one_minus_fc
            + flat.take(i11) * fr * fc
        )

    def _sample_point(self, values: np.ndarray, x: float, y: float) -> np.float64:
        """:meth:`sample_bilinear` of one point: the same arithmetic on Python floats, a few
        microseconds instead of tens (the controller and its guard ask point by point)."""
        height, width = self.shape
        row = min(max((y - self.origin_y) / self.resolution - 0.5, 0.0), height - 1.0)
        col = min(max((x - self.origin_x) / self.resolution - 0.5, 0.0), width - 1.0)
        r0 = min(math.floor(row), max(height - 2, 0))
        c0 = min(math.floor(col), max(width - 2, 0))
        r1, c1 = min(r0 + 1, height - 1), min(c0 + 1, width - 1)
        fr, fc = row - r0, col - c0
        item = values.item
        return np.float64(item(r0, c0) * (1 - fr) * (1 - fc) + item(r0, c1) * (1 - fr) * fc
                          + item(r1, c0) * fr * (1 - fc) + item(r1, c1) * fr * fc)

    def resampled(self, resolution: float) -> "GridSpec":
        """A grid over the same extent (rounded up to whole cells) at another resolution."""
        x_min, x_max, y_min, y_max = self.extent
        return GridSpec(
            x_min,
            y_min,
            resolution,
            max(1, int(np.ceil((x_max - x_min) / resolution - 1e-9))),
            max(1, int(np.ceil((y_max - y_min) / resolution - 1e-9))),
        )

    @staticmethod
    def covering(x_min: float, x_max: float, y_min: float, y_max: float, resolution: float) -> "GridSpec":
        """The smallest grid of the given resolution covering a box, snapped to multiples of it."""
        if not (x_max > x_min and y_max > y_min):
            raise ValueError(f"empty box x[{x_min}, {x_max}] y[{y_min}, {y_max}]")
        x0 = np.floor(x_min / resolution) * resolution
        y0 = np.floor(y_min / resolution) * resolution
        width = int(np.ceil((x_max - x0) / resolution - 1e-9))
        height = int(np.ceil((y_max - y0) / resolution - 1e-9))
        return GridSpec(float(x0), float(y0), float(resolution), max(width, 1), max(height, 1))
