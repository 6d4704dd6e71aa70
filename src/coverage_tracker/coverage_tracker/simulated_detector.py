"""A detector that fires with exactly the modelled recall, per person and per image.

The check of the search model against its own assumptions: a person at ground point
``x`` is found in one image with probability ``Gamma(gsd(|R|))`` if ``x`` is in the FOV
pyramid and in line of sight over the DEM, else never (eq. 1), independently of the
other images. Evaluated at the person's own position, not at a grid cell's centre, so it
is independent of the coverage grid; with people drawn from the prior, the expected
fraction found equals the coverage model's ``eta`` under ``independent_looks``.
"""
from __future__ import annotations

import numpy as np

from sar_common.grid import GridSpec
from sar_common.presets import CameraSpec

from coverage_tracker.recall import RecallTable
from coverage_tracker.sensing import DEFAULT_CLEARANCE, _as_rotation, gsd_cm, in_fov, line_of_sight


def person_detection_probability(
    grid: GridSpec,
    elevation: np.ndarray,
    people: np.ndarray,
    camera_position: np.ndarray,
    orientation,
    spec: CameraSpec,
    recall_table: RecallTable,
    *,
    occlusion: bool = True,
    clearance: float = DEFAULT_CLEARANCE,
) -> np.ndarray:
    """(n,) probability that one image finds each person (n, 3) ENU ground points."""
    pts = np.asarray(people, dtype=float).reshape(-1, 3)
    cam = np.asarray(camera_position, dtype=float).reshape(3)
    rotation = _as_rotation(orientation, 0.0)
    rel = pts - cam
    p = np.zeros(len(pts))
    cand = in_fov(rel, rotation, spec) & np.all(np.isfinite(pts), axis=1)
    idx = np.flatnonzero(cand)
    if idx.size and occlusion:
        idx = idx[line_of_sight(grid, elevation, pts[idx], cam, clearance=clearance)]
    p[idx] = recall_table.recall_at(gsd_cm(spec, np.linalg.norm(rel[idx], axis=1)))
    return p


def sample_people(grid: GridSpec, elevation: np.ndarray, prior: np.ndarray, count: int,
                  rng: np.random.Generator) -> np.ndarray:
    """(count, 3) people drawn from the prior: a cell by its mass, then uniformly inside it,
    on the terrain (bilinear)."""
    weights = np.where(np.isfinite(prior), np.maximum(np.nan_to_num(prior), 0.0), 0.0).ravel()
    if not weights.sum() > 0:
        raise ValueError("prior has no mass")
    cells = rng.choice(weights.size, size=count, p=weights / weights.sum())
    rows, cols = np.divmod(cells, grid.width)
    x = grid.x_centers()[cols] + (rng.random(count) - 0.5) * grid.resolution
    y = grid.y_centers()[rows] + (rng.random(count) - 0.5) * grid.resolution
    return np.column_stack((x, y, grid.sample_bilinear(elevation, x, y)))
