"""Camera sensing model: field of view, GSD, terrain occlusion and detection probability.

This implements eq. (1) of the paper: a ground point ``p`` at position ``R`` relative to
the camera is detected with probability ``psi(R) = Gamma(|R|)`` if ``R`` lies in the
camera's field-of-view pyramid and the line of sight is not blocked by terrain, else 0;
``Gamma`` is the detector recall (Table 1) at the ground sampling distance of that point.

Camera convention (the simulator and the detector follow it)
------------------------------------------------------------
The camera is a pinhole with an **optical frame** as in REP-103 ``*_optical``:
``x`` = image right (along the image width, ``horizontal_fov``), ``y`` = image down
(along the image height, ``vertical_fov``), ``z`` = forward along the optical axis.
``CameraCapture.camera_pose`` is this frame's pose in the ENU ``map`` frame.

With the gimbal pointing straight down (nadir) and the camera yawed with the UAV
heading ``psi`` (ENU yaw, 0 = east, counter-clockwise positive), the image is oriented
like a DJI gimbal at -90 deg pitch: **the top of the image points along the heading**.
Hence

- image width (``horizontal_fov``, the long side) lies **across track**; image right
  is the UAV's starboard side, ENU direction ``(sin psi, -cos psi, 0)``;
- image height (``vertical_fov``) lies **along track**; image down is aft,
  ENU direction ``(-cos psi, -sin psi, 0)``;
- optical axis = ENU ``(0, 0, -1)``.

:func:`nadir_optical_rotation` gives this rotation and :func:`nadir_optical_quaternion`
its quaternion for filling ``camera_pose.orientation``. On flat ground at height ``h``
the footprint is ``2 h tan(hfov/2)`` across track by ``2 h tan(vfov/2)`` along track
(:func:`nadir_footprint`). Any other orientation (a tilted gimbal) is handled by passing
the optical frame's rotation or quaternion.

GSD of a ground point
---------------------
Eqs. (7)-(8) give the GSD at the nadir for a height ``h``. For a point off the nadir the
paper's ``Gamma(|R|)`` depends on the camera-point distance, so each point's GSD is
eqs. (7)-(8) with ``h`` replaced by the **slant range** ``|R|``. The range rather than
the depth along the optical axis because (a) it is what eq. (1) uses; (b) on flat ground
the depth is the same over the whole nadir footprint, so a depth-based model could not
show the fall-off of detection probability away from the nadir that the paper's Figure 1
shows, while the range does (a far, obliquely seen person covers fewer pixels); (c) it is
independent of the image orientation and never finer than the depth-based value, so it
does not over-credit image corners. At the nadir of flat ground both equal ``h``.
The two GSDs of eqs. (7)-(8) agree for the paper's cameras to 0.1 %; the coarser one is
used.

Occlusion
---------
A point in the pyramid is seen only if the segment from it to the camera stays above the
terrain: the segment is sampled every ``ray_step`` metres (default half a cell) of
horizontal distance, the DEM is interpolated bilinearly there
(``GridSpec.sample_bilinear``), and the point is hidden if the terrain rises more than
``clearance`` above the segment at any sample. Only cells inside a conservative bounding
box of the footprint are examined, and each ray is marched only up to the height of the
highest terrain in that box (nothing above it can block). NaN elevations (no data) are
never seen and never block.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sar_common.frames import camera_optical_orientation, rotation_from_quaternion
from sar_common.grid import GridSpec
from sar_common.presets import CameraSpec

from coverage_tracker.recall import RecallTable

DEFAULT_CLEARANCE = 0.05    # [m] terrain must rise this far above a ray to block it (DEM noise margin)
DEFAULT_RAY_STEP_FRACTION = 0.5  # ray samples per cell edge: 0.5 = two samples per cell
_MAX_SAMPLES_PER_CHUNK = 2_000_000  # bound on temporary arrays while marching rays


# --------------------------------------------------------------------------- geometry
def nadir_optical_rotation(yaw: float) -> np.ndarray:
    """Rotation matrix (columns = optical x, y, z axes in ENU) of a nadir camera at heading ``yaw``."""
    s, c = np.sin(yaw), np.cos(yaw)
    return np.array(
        [
            [s, -c, 0.0],
            [-c, -s, 0.0],
            [0.0, 0.0, -1.0],
        ]
    )


def nadir_optical_quaternion(yaw: float) -> tuple[float, float, float, float]:
    """Quaternion ``(x, y, z, w)`` of :func:`nadir_optical_rotation` (for ``camera_pose.orientation``):
    the one nadir camera orientation, :func:`sar_common.frames.camera_optical_orientation`."""
    return camera_optical_orientation(float(yaw))


def _as_rotation(orientation, yaw: float) -> np.ndarray:
    if orientation is None:
        if not np.isfinite(yaw):
            raise ValueError(f"camera yaw must be finite, got {yaw}")
        return nadir_optical_rotation(float(yaw))
    arr = np.asarray(orientation, dtype=float)
    if arr.shape == (4,):
        return rotation_from_quaternion(arr)
    if arr.shape == (3, 3):
        if not np.all(np.isfinite(arr)) or not np.allclose(arr.T @ arr, np.eye(3), atol=1e-6):
            raise ValueError("orientation matrix must be a finite rotation matrix")
        return arr
    raise ValueError(f"orientation must be a quaternion (x, y, z, w) or a 3x3 matrix, got shape {arr.shape}")


def camera_spec_from(
    horizontal_fov: float, vertical_fov: float, image_width: int, image_height: int, name: str = "custom"
) -> CameraSpec:
    """A CameraSpec from explicit intrinsics (e.g. a CameraCapture message), validated."""
    for label, value in (("horizontal_fov", horizontal_fov), ("vertical_fov", vertical_fov)):
        if not (np.isfinite(value) and 0.0 < value < np.pi):
            raise ValueError(f"{label} must be in (0, pi) rad, got {value}")
    for label, value in (("image_width", image_width), ("image_height", image_height)):
        if int(value) < 1:
            raise ValueError(f"{label} must be >= 1 px, got {value}")
    return CameraSpec(name, float(horizontal_fov), float(vertical_fov), int(image_width), int(image_height), 0.0)


def nadir_footprint(spec: CameraSpec, height: float) -> tuple[float, float]:
    """(width_m, height_m) of the nadir footprint on flat ground ``height`` metres below.

    ``width_m`` spans the image width (across track), ``height_m`` the image height
    (along track).
    """
    if not (np.isfinite(height) and height >= 0.0):
        raise ValueError(f"height must be finite and >= 0, got {height}")
    return (
        2.0 * height * float(np.tan(spec.horizontal_fov / 2.0)),
        2.0 * height * float(np.tan(spec.vertical_fov / 2.0)),
    )


def _gsd_per_metre(spec: CameraSpec) -> float:
    """GSD [cm/px] per metre of distance: the coarser of eqs. (7) and (8) divided by h."""
    return 100.0 * max(
        2.0 * np.tan(spec.horizontal_fov / 2.0) / spec.image_width,
        2.0 * np.tan(spec.vertical_fov / 2.0) / spec.image_height,
    )


def gsd_cm(spec: CameraSpec, height: np.ndarray | float) -> np.ndarray | float:
    """GSD [cm/px] at a distance ``height`` [m] (eqs. 7-8, the coarser axis); vectorised.

    Pass the height above ground for the nadir GSD, or the slant range for a point's GSD.
    """
    h = np.asarray(height, dtype=float)
    out = _gsd_per_metre(spec) * h
    return float(out) if out.ndim == 0 else out


def max_detection_range(spec: CameraSpec, recall_table: RecallTable) -> float:
    """Slant range [m] beyond which the GSD exceeds the table's last bin (recall 0)."""
    return recall_table.max_gsd_cm / _gsd_per_metre(spec)


def in_fov(relative_enu: np.ndarray, rotation: np.ndarray, spec: CameraSpec) -> np.ndarray:
    """Eq. (1)'s ``R in Omega_FOV``: points (..., 3) relative to the camera inside the FOV pyramid."""
    r = np.asarray(relative_enu, dtype=float)
    local = r @ rotation  # components along the optical x, y, z axes
    x, y, z = local[..., 0], local[..., 1], local[..., 2]
    return (z > 0.0) & (np.abs(x) <= z * np.tan(spec.horizontal_fov / 2.0)) & (
        np.abs(y) <= z * np.tan(spec.vertical_fov / 2.0)
    )


# --------------------------------------------------------------------------- footprint box
def _corner_rays(rotation: np.ndarray, spec: CameraSpec) -> np.ndarray:
    th, tv = np.tan(spec.horizontal_fov / 2.0), np.tan(spec.vertical_fov / 2.0)
    local = np.array([[sx * th, sy * tv, 1.0] for sx in (-1, 1) for sy in (-1, 1)])
    return local @ rotation.T  # (4, 3) ENU directions


def _window(grid: GridSpec, x_min: float, x_max: float, y_min: float, y_max: float) -> tuple[slice, slice]:
    """Rows/cols of the cells whose centres fall in a box (may be empty)."""
    c0 = int(np.ceil((x_min - grid.origin_x) / grid.resolution - 0.5))
    c1 = int(np.floor((x_max - grid.origin_x) / grid.resolution - 0.5)) + 1
    r0 = int(np.ceil((y_min - grid.origin_y) / grid.resolution - 0.5))
    r1 = int(np.floor((y_max - grid.origin_y) / grid.resolution - 0.5)) + 1
    c0, c1 = max(c0, 0), min(c1, grid.width)
    r0, r1 = max(r0, 0), min(r1, grid.height)
    return slice(r0, max(r0, r1)), slice(c0, max(c0, c1))


def footprint_window(
    grid: GridSpec,
    elevation: np.ndarray,
    camera_position: np.ndarray,
    rotation: np.ndarray,
    spec: CameraSpec,
    max_range: float,
) -> tuple[slice, slice]:
    """Conservative (row, col) window holding every cell the camera can see within ``max_range``.

    The pyramid between the camera and the lowest terrain below it projects into the hull of
    the camera and the corner rays' hits on the plane of that lowest terrain; the lowest
    terrain is re-evaluated over the shrinking window until the window is stable.
    """
    cx, cy, cz = (float(v) for v in camera_position)
    box = [cx - max_range, cx + max_range, cy - max_range, cy + max_range]
    rows, cols = _window(grid, *box)
    rays = _corner_rays(rotation, spec)
    if np.any(rays[:, 2] >= -1e-9):
        return rows, cols  # a corner ray points at or above the horizon: only the range bounds it
    for _ in range(4):
        patch = elevation[rows, cols]
        if patch.size == 0 or not np.any(np.isfinite(patch)):
            return slice(0, 0), slice(0, 0)
        z_low = float(np.nanmin(patch))
        if z_low >= cz:
            return slice(0, 0), slice(0, 0)  # all terrain here is above a downward-looking camera
        t = (z_low - cz) / rays[:, 2]
        xs = np.append(cx + t * rays[:, 0], cx)
        ys = np.append(cy + t * rays[:, 1], cy)
        new_box = [
            max(box[0], xs.min()),
            min(box[1], xs.max()),
            max(box[2], ys.min()),
            min(box[3], ys.max()),
        ]
        new_rows, new_cols = _window(grid, *new_box)
        if (new_rows, new_cols) == (rows, cols):
            break
        box, rows, cols = new_box, new_rows, new_cols
    return rows, cols


# --------------------------------------------------------------------------- occlusion
def line_of_sight(
    grid: GridSpec,
    elevation: np.ndarray,
    points: np.ndarray,
    camera_position: np.ndarray,
    *,
    ray_step: float | None = None,
    clearance: float = DEFAULT_CLEARANCE,
    terrain_ceiling: float | None = None,
) -> np.ndarray:
    """Boolean (n,): whether each ground point (n, 3) sees the camera over the DEM.

    Vectorised ray marching: all samples of all rays are laid out in one flat array
    (ragged, via ``np.repeat``), sampled at once and reduced per ray. ``terrain_ceiling``
    (the highest terrain the rays can pass over) lets rays stop where they clear it.
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    n = pts.shape[0]
    visible = np.ones(n, dtype=bool)
    if n == 0:
        return visible
    step = grid.resolution * DEFAULT_RAY_STEP_FRACTION if ray_step is None else float(ray_step)
    if not (step > 0 and np.isfinite(step)):
        raise ValueError(f"ray_step must be positive, got {ray_step}")
    cx, cy, cz = (float(v) for v in camera_position)
    dx, dy, dz = cx - pts[:, 0], cy - pts[:, 1], cz - pts[:, 2]
    dist = np.hypot(dx, dy)
    # Horizontal distance to march: up to where the ray clears the ceiling (or all the way).
    march = dist.copy()
    if terrain_ceiling is not None and np.isfinite(terrain_ceiling):
        rising = dz > 0
        frac = np.ones(n)
        frac[rising] = np.clip((terrain_ceiling + clearance - pts[rising, 2]) / dz[rising], 0.0, 1.0)
        march = dist * frac
    # Samples at s = k * step, k = 1..K, strictly before the camera's own position.
    counts = np.floor(march / step).astype(np.int64)
    counts = np.where(counts * step >= dist - 1e-9, np.maximum(counts - 1, 0), counts)
    with np.errstate(invalid="ignore", divide="ignore"):
        ux = np.where(dist > 0, dx / dist, 0.0)
        uy = np.where(dist > 0, dy / dist, 0.0)
        slope = np.where(dist > 0, dz / dist, 0.0)
    rays = np.flatnonzero(counts > 0)
    if rays.size == 0:
        return visible
    cum = np.cumsum(counts[rays])
    start = 0
    while start < rays.size:
        # Chunk so that at most _MAX_SAMPLES_PER_CHUNK samples are alive at once.
        base = cum[start - 1] if start else 0
        stop = int(np.searchsorted(cum, base + _MAX_SAMPLES_PER_CHUNK, side="right"))
        stop = max(stop, start + 1)
        chunk = rays[start:stop]
        k_counts = counts[chunk]
        owner = np.repeat(np.arange(chunk.size), k_counts)
        offsets = np.cumsum(k_counts) - k_counts
        k = np.arange(owner.size) - np.repeat(offsets, k_counts) + 1
        s = k * step
        ray = chunk[owner]
        sx = pts[ray, 0] + ux[ray] * s
        sy = pts[ray, 1] + uy[ray] * s
        sz = pts[ray, 2] + slope[ray] * s
        terrain = grid.sample_bilinear(elevation, sx, sy)
        blocked = terrain > sz + clearance  # NaN terrain compares False: it never blocks
        hits = np.bincount(owner[blocked], minlength=chunk.size)
        visible[chunk[hits > 0]] = False
        start = stop
    return visible


# --------------------------------------------------------------------------- detection
@dataclass(frozen=True)
class Sensing:
    """Everything one image tells about the grid, over the footprint's bounding window."""

    rows: slice
    cols: slice
    p: np.ndarray        # detection probability per cell of the window, eq. (1)
    seen: np.ndarray     # in the FOV and in line of sight (regardless of recall)
    gsd_cm: np.ndarray   # per-cell GSD at the slant range (NaN where not seen)

    def footprint_area(self, grid: GridSpec) -> float:
        """Planimetric area of the visible ground of the image [m^2]."""
        return float(np.count_nonzero(self.seen)) * grid.cell_area


def sense(
    grid: GridSpec,
    elevation: np.ndarray,
    camera_position,
    yaw: float,
    spec: CameraSpec,
    recall_table: RecallTable,
    *,
    orientation=None,
    occlusion: bool = True,
    ray_step: float | None = None,
    clearance: float = DEFAULT_CLEARANCE,
) -> Sensing:
    """Detection model of one image (eq. 1 with occlusion); see the module docstring.

    ``orientation`` (quaternion ``(x, y, z, w)`` or 3x3 matrix of the optical frame in
    ENU) overrides the nadir camera at heading ``yaw``. Seen-but-beyond-characterised
    cells (GSD above the table) are in ``seen`` with ``p = 0``.
    """
    if elevation.shape != grid.shape:
        raise ValueError(f"elevation shape {elevation.shape} != grid shape {grid.shape}")
    cam = np.asarray(camera_position, dtype=float).reshape(3)
    if not np.all(np.isfinite(cam)):
        raise ValueError(f"camera position must be finite, got {cam.tolist()}")
    rotation = _as_rotation(orientation, yaw)
    r_max = max_detection_range(spec, recall_table)
    rows, cols = footprint_window(grid, elevation, cam, rotation, spec, r_max)
    shape = (rows.stop - rows.start, cols.stop - cols.start)
    p = np.zeros(shape)
    seen = np.zeros(shape, dtype=bool)
    gsd = np.full(shape, np.nan)
    if p.size == 0:
        return Sensing(rows, cols, p, seen, gsd)
    z = elevation[rows, cols].astype(float)
    xs = grid.x_centers()[cols]
    ys = grid.y_centers()[rows]
    rel = np.empty(shape + (3,))
    rel[..., 0] = xs[None, :] - cam[0]
    rel[..., 1] = ys[:, None] - cam[1]
    rel[..., 2] = z - cam[2]
    rng = np.sqrt(np.einsum("...i,...i->...", rel, rel))
    cand = in_fov(rel, rotation, spec) & np.isfinite(z) & (rng <= r_max)
    ii, jj = np.nonzero(cand)
    if ii.size and occlusion:
        points = np.column_stack((xs[jj], ys[ii], z[ii, jj]))
        # Highest terrain the rays can cross: the window plus one cell (bilinear support).
        r_lo, r_hi = max(rows.start - 1, 0), min(rows.stop + 1, grid.height)
        c_lo, c_hi = max(cols.start - 1, 0), min(cols.stop + 1, grid.width)
        ceiling = float(np.nanmax(elevation[r_lo:r_hi, c_lo:c_hi]))
        ok = line_of_sight(
            grid, elevation, points, cam, ray_step=ray_step, clearance=clearance, terrain_ceiling=ceiling
        )
        ii, jj = ii[ok], jj[ok]
    seen[ii, jj] = True
    g = gsd_cm(spec, rng[ii, jj])
    gsd[ii, jj] = g
    p[ii, jj] = recall_table.recall_at(g)
    return Sensing(rows, cols, p, seen, gsd)


def detection_probability(
    grid: GridSpec,
    elevation: np.ndarray,
    camera_position,
    yaw: float,
    spec: CameraSpec,
    recall_table: RecallTable,
    **kwargs,
) -> tuple[slice, slice, np.ndarray]:
    """(row_slice, col_slice, p_window): eq. (1) over the footprint's bounding window.

    Keyword arguments are those of :func:`sense` (``orientation``, ``occlusion``,
    ``ray_step``, ``clearance``).
    """
    result = sense(grid, elevation, camera_position, yaw, spec, recall_table, **kwargs)
    return result.rows, result.cols, result.p
