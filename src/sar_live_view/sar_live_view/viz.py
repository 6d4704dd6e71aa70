"""Pure conversions of the project's fields and geometry to what standard viewers draw (no rclpy).

``nav_msgs/OccupancyGrid`` cells are int8 0..100 with -1 for unknown; a RasterField's
layout (row-major, row 0 south, origin at the south-west corner of cell (0, 0)) is the
OccupancyGrid layout, so only the values are scaled. The scale of each field is chosen so
that a viewer's colour map means the same thing all along a run: m against the prior's
maximum (it only falls), c as the probability of detection 1 - exp(-c), u and the terrain
against their own range.
"""
from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

UNKNOWN = -1
OCCUPIED = 100


def occupancy_values(values: np.ndarray, low: float, high: float) -> np.ndarray:
    """int8 cells: ``low`` -> 0, ``high`` -> 100, linear between and clipped; NaN -> -1."""
    if not (math.isfinite(low) and math.isfinite(high)):
        raise ValueError(f"scale bounds must be finite, got {low}, {high}")
    values = np.asarray(values, dtype=float)
    finite = np.isfinite(values)
    span = high - low
    scaled = np.zeros(values.shape) if span <= 0 else (np.where(finite, values, low) - low) * (OCCUPIED / span)
    cells = np.clip(np.rint(scaled), 0, OCCUPIED).astype(np.int8)
    cells[~finite] = UNKNOWN
    return cells


def finite_range(values: np.ndarray) -> tuple[float, float]:
    """(min, max) of the finite values; (0, 0) when there are none."""
    finite = np.asarray(values, dtype=float)
    finite = finite[np.isfinite(finite)]
    if finite.size == 0:
        return 0.0, 0.0
    return float(finite.min()), float(finite.max())


def detection_probability(coverage: np.ndarray) -> np.ndarray:
    """1 - exp(-c): the probability that a person in the cell was detected (NaN kept)."""
    return -np.expm1(-np.asarray(coverage, dtype=float))


def closed_ring(vertices: np.ndarray) -> np.ndarray:
    """(N, 2) polygon vertices with the first repeated at the end (a LINE_STRIP draws it closed)."""
    vertices = np.asarray(vertices, dtype=float).reshape(-1, 2)
    if len(vertices) == 0:
        return vertices
    if np.array_equal(vertices[0], vertices[-1]):
        return vertices
    return np.vstack([vertices, vertices[:1]])


def polygon_centroid(vertices: np.ndarray) -> tuple[float, float]:
    """Area centroid of a simple polygon (vertex mean when it is degenerate)."""
    v = np.asarray(vertices, dtype=float).reshape(-1, 2)
    if len(v) == 0:
        raise ValueError("polygon has no vertices")
    x, y = v[:, 0], v[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cross = x * yn - xn * y
    area = cross.sum() / 2.0
    if abs(area) < 1e-12:
        return float(x.mean()), float(y.mean())
    return float(((x + xn) * cross).sum() / (6 * area)), float(((y + yn) * cross).sum() / (6 * area))


# One colour per UAV for routes and detections (RGBA, 0..1): tab10's first entries.
UAV_COLOURS: Sequence[tuple[float, float, float, float]] = (
    (0.12, 0.47, 0.71, 1.0), (1.00, 0.50, 0.05, 1.0), (0.17, 0.63, 0.17, 1.0), (0.84, 0.15, 0.16, 1.0),
    (0.58, 0.40, 0.74, 1.0), (0.55, 0.34, 0.29, 1.0), (0.89, 0.47, 0.76, 1.0), (0.50, 0.50, 0.50, 1.0),
)


def uav_colour(index: int) -> tuple[float, float, float, float]:
    return UAV_COLOURS[index % len(UAV_COLOURS)]
