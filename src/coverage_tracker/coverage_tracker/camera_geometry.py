"""Georeferencing: pixel <-> ENU ray of a pinhole camera, ray-DEM intersection, lat/lon.

The camera convention is the one of ``coverage_tracker.sensing`` (REP-103 optical frame:
x = image right, y = image down, z = optical axis; a nadir camera at heading ``psi`` has
the top of the image along the heading). Its rotation functions are used as they are.

Pixel coordinates are continuous: the image's top-left corner is ``(0, 0)``, pixel
``(col, row)`` covers ``[col, col+1) x [row, row+1)``, so its centre is ``(col+0.5,
row+0.5)`` and the principal point is ``(W/2, H/2)``. Focal lengths follow from the
full fields of view: ``fx = (W/2) / tan(hfov/2)``, ``fy = (H/2) / tan(vfov/2)``, so the
image edges lie exactly on the FOV pyramid of ``sensing.in_fov``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sar_common.geodesy import GeoAnchor
from sar_common.grid import GridSpec
from sar_common.presets import CameraSpec
from coverage_tracker.sensing import (  # noqa: F401 - re-exported: one convention for the stack
    _as_rotation,
    nadir_optical_quaternion,
    nadir_optical_rotation,
    rotation_from_quaternion,
)

BISECTION_STEPS = 8


@dataclass(frozen=True)
class Intrinsics:
    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int


def intrinsics(spec: CameraSpec) -> Intrinsics:
    """Pinhole intrinsics [px] of a camera spec (principal point at the image centre)."""
    w, h = int(spec.image_width), int(spec.image_height)
    return Intrinsics(
        fx=(w / 2.0) / float(np.tan(spec.horizontal_fov / 2.0)),
        fy=(h / 2.0) / float(np.tan(spec.vertical_fov / 2.0)),
        cx=w / 2.0,
        cy=h / 2.0,
        width=w,
        height=h,
    )


def camera_rotation(orientation=None, yaw: float = 0.0) -> np.ndarray:
    """Optical-frame rotation (columns = optical axes in ENU): a quaternion ``(x, y, z, w)``,
    a 3x3 matrix, or ``None`` for the nadir camera at heading ``yaw``."""
    return _as_rotation(orientation, yaw)


def pixel_rays(u, v, spec: CameraSpec, rotation: np.ndarray) -> np.ndarray:
    """Unit ENU directions ``(n, 3)`` of the rays through continuous pixel coordinates ``u, v``."""
    k = intrinsics(spec)
    u = np.asarray(u, dtype=float).reshape(-1)
    v = np.asarray(v, dtype=float).reshape(-1)
    local = np.column_stack(((u - k.cx) / k.fx, (v - k.cy) / k.fy, np.ones_like(u)))
    d = local @ np.asarray(rotation, dtype=float).T
    # |d| summed as np.linalg.norm sums a row of three (the same bits), without the cost of
    # its reduction along a short axis (half the function's time on an image's rays)
    x, y, z = d[:, 0], d[:, 1], d[:, 2]
    norm = x * x
    norm += y * y
    norm += z * z
    d /= np.sqrt(norm, out=norm)[:, None]
    return d


def project_points(points_enu, camera_position, rotation: np.ndarray, spec: CameraSpec):
    """ENU points ``(n, 3)`` -> ``(u, v, depth)``; depth <= 0 means behind the camera (u, v NaN)."""
    k = intrinsics(spec)
    rel = np.asarray(points_enu, dtype=float).reshape(-1, 3) - np.asarray(camera_position, dtype=float).reshape(3)
    local = rel @ np.asarray(rotation, dtype=float)
    z = local[:, 2]
    with np.errstate(invalid="ignore", divide="ignore"):
        u = np.where(z > 0, k.fx * local[:, 0] / z + k.cx, np.nan)
        v = np.where(z > 0, k.fy * local[:, 1] / z + k.cy, np.nan)
    return u, v, z


def in_image(u, v, spec: CameraSpec) -> np.ndarray:
    u = np.asarray(u, dtype=float)
    v = np.asarray(v, dtype=float)
    return (u >= 0) & (u <= spec.image_width) & (v >= 0) & (v <= spec.image_height)


def intersect_dem(
    grid: GridSpec,
    elevation: np.ndarray,
    origin,
    directions: np.ndarray,
    *,
    step: float | None = None,
    z_bounds: tuple[float, float] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """First intersection of rays with the bilinear DEM surface.

    Returns ``(points (n, 3), valid (n,))``. Each ray is marched in steps of ``step``
    metres of ray length (default half a cell) between the heights ``z_bounds =
    (z_min, z_max)`` of the terrain it can meet (default: the whole grid), and the
    first crossing is refined by bisection. Rays that leave the grid, point upwards or
    meet only no-data cells are invalid (points NaN): a position is never guessed.
    """
    o = np.asarray(origin, dtype=float).reshape(3)
    d = np.asarray(directions, dtype=float).reshape(-1, 3)
    n = d.shape[0]
    out = np.full((n, 3), np.nan)
    valid = np.zeros(n, dtype=bool)
    if not np.all(np.isfinite(o)):
        raise ValueError(f"ray origin must be finite, got {o.tolist()}")
    if elevation.shape != grid.shape:
        raise ValueError(f"elevation shape {elevation.shape} != grid shape {grid.shape}")
    if n == 0:
        return out, valid
    if z_bounds is None:
        z_lo, z_hi = float(np.nanmin(elevation)), float(np.nanmax(elevation))
    else:
        z_lo, z_hi = (float(z) for z in z_bounds)
    ds = grid.resolution * 0.5 if step is None else float(step)
    if not (ds > 0 and np.isfinite(ds)):
        raise ValueError(f"step must be positive, got {step}")
    down = np.isfinite(d).all(axis=1) & (d[:, 2] < -1e-9)
    if z_lo >= o[2]:
        down[:] = False  # the camera is below all terrain it could see
    idx = np.flatnonzero(down)
    if idx.size == 0:
        return out, valid
    dz = d[idx, 2]
    t0 = np.maximum((o[2] - z_hi) / -dz, 0.0)  # where the ray reaches the highest terrain
    t1 = (o[2] - z_lo) / -dz                   # where it is below the lowest
    # Step in ray length so that the horizontal advance per step is ``ds``: between two
    # samples the bilinear surface is then nearly planar along the ray (no crossing missed);
    # steep rays take long steps because their height gap changes monotonically.
    horiz = np.hypot(d[idx, 0], d[idx, 1])
    step_t = np.minimum(ds / np.maximum(horiz, 1e-9), np.maximum(t1 - t0, 0.0) + ds)

    def gap(t: np.ndarray, rays: np.ndarray) -> np.ndarray:
        p = o + t[:, None] * d[rays]
        ok = grid.contains(p[:, 0], p[:, 1])
        g = np.full(t.shape, np.nan)
        if ok.any():
            g[ok] = p[ok, 2] - grid.sample_bilinear(elevation, p[ok, 0], p[ok, 1])
        return g

    lo = t0.copy()
    g_lo = gap(lo, idx)
    hit_hi = np.full(idx.size, np.nan)
    active = np.ones(idx.size, dtype=bool)
    # Rays starting at or below the surface (camera inside the terrain's bounding box edge).
    start_below = np.isfinite(g_lo) & (g_lo <= 0)
    hit_hi[start_below] = lo[start_below]
    active &= ~start_below
    t = lo.copy()
    while active.any():
        a = np.flatnonzero(active)
        t_next = t[a] + step_t[a]
        g_next = gap(t_next, idx[a])
        crossed = np.isfinite(g_next) & (g_next <= 0)
        hit_hi[a[crossed]] = t_next[crossed]
        lo[a] = np.where(crossed, t[a], t_next)
        t[a] = t_next
        active[a] = ~crossed & (t_next < t1[a] + ds)
    found = np.isfinite(hit_hi)
    if not found.any():
        return out, valid
    f = np.flatnonzero(found)
    a_t, b_t = lo[f].copy(), hit_hi[f].copy()
    for _ in range(BISECTION_STEPS):
        mid = 0.5 * (a_t + b_t)
        g = gap(mid, idx[f])
        below = ~(g > 0)  # NaN counts as below: keeps the bracket on the known-good side
        b_t = np.where(below, mid, b_t)
        a_t = np.where(below, a_t, mid)
    # Final point: linear interpolation of the height gap inside the last bracket.
    ga, gb = gap(a_t, idx[f]), gap(b_t, idx[f])
    with np.errstate(invalid="ignore", divide="ignore"):
        w = np.where(np.isfinite(ga) & np.isfinite(gb) & (ga - gb > 0), ga / (ga - gb), 1.0)
    t_hit = a_t + np.clip(w, 0.0, 1.0) * (b_t - a_t)
    pts = o + t_hit[:, None] * d[idx[f]]
    good = grid.contains(pts[:, 0], pts[:, 1]) & np.isfinite(pts).all(axis=1)
    out[idx[f[good]]] = pts[good]
    valid[idx[f[good]]] = True
    return out, valid


def local_z_bounds(grid: GridSpec, elevation: np.ndarray, x_min: float, x_max: float,
                   y_min: float, y_max: float) -> tuple[float, float]:
    """(min, max) terrain height over a box (one cell margin for bilinear support); grid-wide if empty."""
    r0, c0 = grid.cell_index(x_min, y_min)
    r1, c1 = grid.cell_index(x_max, y_max)
    patch = elevation[max(int(r0) - 1, 0): int(r1) + 2, max(int(c0) - 1, 0): int(c1) + 2]
    if patch.size == 0 or not np.isfinite(patch).any():
        return float(np.nanmin(elevation)), float(np.nanmax(elevation))
    return float(np.nanmin(patch)), float(np.nanmax(patch))


def pixels_to_ground(
    u, v, spec: CameraSpec, camera_position, rotation: np.ndarray, grid: GridSpec, elevation: np.ndarray,
    *, step: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """ENU ground points ``(n, 3)`` and validity of the rays through pixel coordinates ``u, v``."""
    dirs = pixel_rays(u, v, spec, rotation)
    return intersect_dem(grid, elevation, camera_position, dirs, step=step)


def enu_to_geodetic(anchor: GeoAnchor, points: np.ndarray) -> np.ndarray:
    """ENU points ``(n, 3)`` -> ``(n, 3)`` latitude [deg], longitude [deg], altitude [m]."""
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    lat, lon, alt = anchor.to_geodetic(p[:, 0], p[:, 1], p[:, 2])
    return np.column_stack((np.atleast_1d(lat), np.atleast_1d(lon), np.atleast_1d(alt)))


def nadir_gsd_cm(spec: CameraSpec, height_above_ground: float) -> float:
    """Nadir GSD [cm/px], the coarser of eqs. (7) and (8)."""
    return float(max(spec.gsd_cm(height_above_ground)))


def boxes_to_ground(
    boxes: np.ndarray, spec: CameraSpec, camera_position, rotation: np.ndarray, grid: GridSpec,
    elevation: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Ground positions (ENU ``(n, 3)``, validity) of the rays through the boxes' centres.

    The pixel boxes must be in the coordinates of an image of ``spec``'s size.
    """
    b = np.asarray(boxes, dtype=float).reshape(-1, 4)
    if b.shape[0] == 0:
        return np.zeros((0, 3)), np.zeros(0, dtype=bool)
    u = 0.5 * (b[:, 0] + b[:, 2])
    v = 0.5 * (b[:, 1] + b[:, 3])
    cam = np.asarray(camera_position, dtype=float).reshape(3)
    dirs = pixel_rays(u, v, spec, rotation)
    # Search only the terrain heights around the rays' reach (fast on a large DEM).
    z_lo_all = float(np.nanmin(elevation))
    reach = (cam[2] - z_lo_all) / np.maximum(-dirs[:, 2], 0.05)
    ends = cam[:2] + dirs[:, :2] * reach[:, None]
    xs = np.concatenate(([cam[0]], ends[:, 0]))
    ys = np.concatenate(([cam[1]], ends[:, 1]))
    z_bounds = local_z_bounds(grid, elevation, xs.min(), xs.max(), ys.min(), ys.max())
    return intersect_dem(grid, elevation, cam, dirs, z_bounds=z_bounds)
