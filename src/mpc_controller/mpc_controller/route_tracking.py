"""Following the planner's ground route: projection, arc length, heading, curvature, terrain.

The planner publishes a predicted ground route (``nav_msgs/Path``) per UAV. Here it
becomes a :class:`Route` (a polyline with arc length ``s``, heading and curvature, and a
straight extension past both ends so that a horizon longer than the route still has
a path). :func:`terrain_profile` samples the DEM along the route ahead densely (spacing
at most half the DEM resolution, optionally over a corridor of lateral offsets) so that
range maxima over any stretch of route -- which the MPC needs for its height
constraint -- do not miss a ridge between two horizon points.
Units: metres, radians (ENU yaw: 0 = east, counter-clockwise positive).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sar_common.geodesy import wrap_angle
from sar_common.grid import GridSpec


class Terrain:
    """A DEM on a :class:`GridSpec` with bilinear sampling (map-frame z).

    NaN cells (no data) are filled with the highest known elevation so that unknown
    ground is never taken as low ground.
    """

    def __init__(self, grid: GridSpec, elevation: np.ndarray) -> None:
        values = np.asarray(elevation, dtype=float)
        if values.shape != grid.shape:
            raise ValueError(f"elevation shape {values.shape} != grid shape {grid.shape}")
        finite = np.isfinite(values)
        if not np.any(finite):
            raise ValueError("elevation holds no finite value")
        self.grid = grid
        self.nan_cells = int(values.size - np.count_nonzero(finite))
        self.values = np.where(finite, values, float(np.max(values[finite])))
        self.max_height = float(np.max(self.values))

    @property
    def resolution(self) -> float:
        return self.grid.resolution

    def height(self, x: np.ndarray | float, y: np.ndarray | float) -> np.ndarray:
        """Terrain z at points (bilinear, edges clamped)."""
        return self.grid.sample_bilinear(self.values, x, y)


@dataclass(frozen=True)
class Projection:
    s: float                 # arc length of the closest route point [m]
    point: np.ndarray        # (2,) closest route point
    heading: float           # route heading there [rad]
    lateral_error: float     # signed distance, > 0 when the UAV is left of the route [m]
    distance: float          # unsigned distance to the route [m]


class Route:
    """A planar polyline with arc length, heading and curvature.

    ``headings`` (the poses' orientation) are used when given, otherwise the segment
    directions. Queries beyond the ends extrapolate straight along the end headings.
    """

    def __init__(self, points: np.ndarray, headings: np.ndarray | None = None) -> None:
        pts = np.asarray(points, dtype=float)
        if pts.ndim != 2 or pts.shape[1] < 2 or pts.shape[0] < 1:
            raise ValueError(f"route points must be (M, 2), got shape {pts.shape}")
        pts = pts[:, :2]
        if not np.all(np.isfinite(pts)):
            raise ValueError("route points must be finite")
        hdg = None if headings is None else np.asarray(headings, dtype=float).reshape(-1)
        if hdg is not None and (hdg.shape[0] != pts.shape[0] or not np.all(np.isfinite(hdg))):
            raise ValueError("route headings must be finite, one per point")
        # Drop repeated points (zero-length segments carry no direction).
        keep = np.ones(len(pts), dtype=bool)
        keep[1:] = np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-6
        pts = pts[keep]
        hdg = None if hdg is None else hdg[keep]
        if len(pts) == 1:
            if hdg is None:
                raise ValueError("a one-point route needs a heading")
            pts = np.vstack([pts, pts + [math.cos(hdg[0]), math.sin(hdg[0])]])
            hdg = np.array([hdg[0], hdg[0]])
        seg = np.diff(pts, axis=0)
        seg_len = np.linalg.norm(seg, axis=1)
        seg_heading = np.unwrap(np.arctan2(seg[:, 1], seg[:, 0]))
        self.points = pts
        self.s = np.concatenate([[0.0], np.cumsum(seg_len)])
        self._seg = seg
        self._seg_len = seg_len
        self._seg_heading = seg_heading
        self._given_headings = hdg is not None
        if hdg is not None:
            # Unwrapped heading per vertex: interpolation and differences are continuous.
            self.headings = np.unwrap(hdg)
            self._seg_curvature = np.diff(self.headings) / seg_len  # signed [1/m], > 0 turning left
        else:
            # A bare polyline: the heading is the segment's; each turn is spread over the
            # half segments either side of its vertex.
            self.headings = np.concatenate([seg_heading, seg_heading[-1:]])
            turn = np.diff(seg_heading)
            half = 0.5 * (seg_len[:-1] + seg_len[1:])
            k = np.zeros(len(seg_len))
            k[:-1] += 0.5 * turn / half
            k[1:] += 0.5 * turn / half
            self._seg_curvature = k

    @property
    def length(self) -> float:
        return float(self.s[-1])

    def project(self, xy: np.ndarray, s_hint: float | None = None, window: float = math.inf) -> Projection:
        """The closest point of the route (or of its straight extensions) to ``xy``.

        With ``s_hint``, only segments within ``window`` metres of arc length of it are
        considered, so that a route passing near itself (a loop) does not make the
        projection jump to its other pass.
        """
        p = np.asarray(xy, dtype=float).reshape(-1)[:2]
        a = self.points[:-1]
        rel = p - a
        t = np.clip(np.einsum("ij,ij->i", rel, self._seg) / self._seg_len**2, 0.0, 1.0)
        closest = a + t[:, None] * self._seg
        d2 = np.sum((p - closest) ** 2, axis=1)
        if s_hint is not None and math.isfinite(window):
            far = (self.s[1:] < s_hint - window) | (self.s[:-1] > s_hint + window)
            if not np.all(far):
                d2 = np.where(far, np.inf, d2)
        i = int(np.argmin(d2))
        s = float(self.s[i] + t[i] * self._seg_len[i])
        # Before the start or past the end: project on the straight extension.
        if i == 0 and t[0] == 0.0:
            u = self._unit(self.headings[0])
            s = float(min(0.0, (p - self.points[0]) @ u))
        elif i == len(self._seg) - 1 and t[i] == 1.0:
            u = self._unit(self.headings[-1])
            s = float(self.length + max(0.0, (p - self.points[-1]) @ u))
        point = self.point_at(s)
        heading = float(self.heading_at(s))
        offset = p - point
        u = self._unit(heading)
        lateral = float(u[0] * offset[1] - u[1] * offset[0])
        return Projection(s, point, float(wrap_angle(heading)), lateral, float(np.linalg.norm(offset)))

    def point_at(self, s: np.ndarray | float) -> np.ndarray:
        """Route points at arc lengths ``s``: shape (2,) for a scalar, (K, 2) otherwise."""
        s_arr = np.atleast_1d(np.asarray(s, dtype=float))
        x = np.interp(s_arr, self.s, self.points[:, 0])
        y = np.interp(s_arr, self.s, self.points[:, 1])
        before = s_arr < 0.0
        after = s_arr > self.length
        if np.any(before):
            u = self._unit(self.headings[0])
            x[before] = self.points[0, 0] + s_arr[before] * u[0]
            y[before] = self.points[0, 1] + s_arr[before] * u[1]
        if np.any(after):
            u = self._unit(self.headings[-1])
            x[after] = self.points[-1, 0] + (s_arr[after] - self.length) * u[0]
            y[after] = self.points[-1, 1] + (s_arr[after] - self.length) * u[1]
        out = np.column_stack([x, y])
        return out[0] if np.ndim(s) == 0 else out

    def heading_at(self, s: np.ndarray | float) -> np.ndarray:
        """Unwrapped route heading at ``s``: linear between the given vertex headings, or the
        segment's own heading for a bare polyline; constant past the ends."""
        if self._given_headings:
            return np.interp(s, self.s, self.headings)
        s_arr = np.asarray(s, dtype=float)
        idx = np.clip(np.searchsorted(self.s, s_arr, side="right") - 1, 0, len(self._seg_len) - 1)
        return self._seg_heading[idx]

    def curvature_at(self, s: np.ndarray | float) -> np.ndarray:
        """Signed curvature [1/m] at ``s`` (piecewise constant per segment, 0 past the ends)."""
        s_arr = np.asarray(s, dtype=float)
        idx = np.clip(np.searchsorted(self.s, s_arr, side="right") - 1, 0, len(self._seg_len) - 1)
        k = self._seg_curvature[idx]
        return np.where((s_arr < 0.0) | (s_arr > self.length), 0.0, k)

    @staticmethod
    def _unit(angle: float) -> np.ndarray:
        return np.array([math.cos(angle), math.sin(angle)])


def commanded_yaw_rate(yaw: float, target_heading: float, omega_max: float, gain: float = 1.0,
                       feedforward: float = 0.0) -> float:
    """Yaw rate turning ``yaw`` toward ``target_heading``: P on the wrapped error plus feed-forward,
    clipped to ``[-omega_max, omega_max]``."""
    if not (omega_max >= 0.0 and math.isfinite(omega_max)):
        raise ValueError(f"omega_max must be finite and >= 0, got {omega_max}")
    error = float(wrap_angle(target_heading - yaw))
    return float(np.clip(gain * error + feedforward, -omega_max, omega_max))


def desired_course(projection: Projection, lookahead: float) -> float:
    """Course that steers back onto the route: the route heading bent toward the route by
    ``atan(lateral_error / lookahead)`` (a vector-field / pure-pursuit law)."""
    if lookahead <= 0.0:
        raise ValueError("lookahead must be positive")
    return float(wrap_angle(projection.heading - math.atan2(projection.lateral_error, lookahead)))


def running_max(values: np.ndarray, width: int) -> np.ndarray:
    """Maximum over the centred window of odd ``width`` at every sample, the ends extended
    with the edge values (scipy.ndimage's ``maximum_filter1d(mode="nearest")``; numpy only:
    importing scipy.ndimage was about half of the controller's start)."""
    if width < 1 or width % 2 == 0:
        raise ValueError(f"running_max needs an odd window width >= 1, got {width}")
    padded = np.pad(np.asarray(values, dtype=float), width // 2, mode="edge")
    return np.lib.stride_tricks.sliding_window_view(padded, width).max(axis=1)


@dataclass(frozen=True)
class TerrainProfile:
    """Terrain and curvature along the route ahead, on a regular grid of distance ``s``.

    ``s`` is measured from the UAV's projection (0) and may start a little behind it.
    ``height[i]`` is the highest terrain over the corridor cross-section at ``s[i]``,
    ``centre[i]`` the terrain on the route itself.
    """

    s: np.ndarray
    height: np.ndarray
    centre: np.ndarray
    curvature: np.ndarray   # |curvature| [1/m]
    spacing: float

    @property
    def length(self) -> float:
        """Distance covered ahead of the UAV [m]."""
        return float(self.s[-1])

    def height_at(self, s: np.ndarray | float) -> np.ndarray:
        """Terrain on the route at ``s`` (linear between samples)."""
        return np.interp(s, self.s, self.centre)

    def _index_range(self, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        lo = np.asarray(lo, dtype=float)
        hi = np.maximum(np.asarray(hi, dtype=float), lo)
        # Include the samples that bracket the interval, so the maximum bounds the
        # linear interpolation between samples as well.
        last = len(self.s) - 1
        i0 = np.clip(np.floor((lo - self.s[0]) / self.spacing + 1e-9).astype(int), 0, last)
        i1 = np.clip(np.ceil((hi - self.s[0]) / self.spacing - 1e-9).astype(int), 0, last)
        return i0, np.maximum(i1, i0)

    def window_max(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """Highest terrain over each distance interval ``[lo[j], hi[j]]`` (clamped to the profile)."""
        i0, i1 = self._index_range(lo, hi)
        return np.array([self.height[a:b + 1].max() for a, b in zip(i0, i1)])

    def curvature_max(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        i0, i1 = self._index_range(lo, hi)
        return np.array([self.curvature[a:b + 1].max() for a, b in zip(i0, i1)])

    def flyable_reference(self, goal_height: float, climb_gradient: float, descent_gradient: float) -> np.ndarray:
        """The height reference: ``goal_height`` above the terrain, raised ahead of rises
        (by at most ``climb_gradient`` metres per metre, going back from each rise) and
        behind drops (``descent_gradient``), so it can be flown at full speed:
        ``max_sigma h(sigma) + goal - climb * max(sigma - s, 0) - descent * max(s - sigma, 0)``.
        """
        if climb_gradient <= 0 or descent_gradient <= 0:
            raise ValueError("reference gradients must be positive")
        ref = self.height + goal_height
        out = ref.copy()
        up = climb_gradient * self.spacing
        down = descent_gradient * self.spacing
        # Two sweeps of a running maximum that decays linearly with distance.
        for i in range(len(out) - 2, -1, -1):
            out[i] = max(out[i], out[i + 1] - up)
        for i in range(1, len(out)):
            out[i] = max(out[i], out[i - 1] - down)
        return out

    def envelope(self, radius: float, slope: float) -> "TerrainEnvelope":
        """The ``slope``-Lipschitz upper envelope of the terrain dilated by ``radius``
        (see :class:`TerrainEnvelope`)."""
        if radius < 0 or slope <= 0:
            raise ValueError("envelope radius must be >= 0 and slope > 0")
        width = 2 * int(math.ceil(radius / self.spacing)) + 1
        dilated = running_max(self.height, width)
        plus = np.maximum.accumulate(dilated + slope * self.s)                  # max over sigma <= s
        minus = np.maximum.accumulate((dilated - slope * self.s)[::-1])[::-1]   # max over sigma >= s
        return TerrainEnvelope(self.s, dilated, plus, minus, slope, self.spacing)


@dataclass(frozen=True)
class TerrainEnvelope:
    """Convex (linear) stand-ins for "height above terrain" along the route.

    With ``d`` the dilated terrain samples (spacing ``ds``) and ``c`` the slope, the
    envelope is ``E(s) = max_sigma T_sigma(s)`` with the tents
    ``T_sigma(s) = d(sigma) - c * max(0, |s - sigma| - ds)``: every sample is a plateau
    ``ds`` wide each side with flanks of slope ``c``, so ``E(s)`` is at least both samples
    around ``s`` (hence above the linear interpolation of the terrain).

    ``z >= E(s)`` is not convex in ``(s, z)``, but each tent is concave, so replacing it by
    a tangent (a supergradient line) at a guess ``g`` gives a linear constraint that
    bounds the tent everywhere. Grouping the tents by where ``g`` lies on them gives three
    linear constraints (``g`` between samples ``k`` and ``k+1``):

    - tents whose plateau holds ``g`` (samples ``k``, ``k+1``): ``z >= F = max(d_k, d_k+1)``;
    - tents ahead (``g`` on their rising flank, samples ``>= k+2``): ``z - c s >= A``,
      ``A = max (d - c sigma) + c ds``;
    - tents behind (samples ``<= k-1``): ``z + c s >= B``, ``B = max (d + c sigma) + c ds``.

    Any ``(s, z)`` meeting all three clears every tent, so the terrain, wherever ``s``
    lands; at ``s = g`` they are exactly ``z >= E(g)``.
    """

    s: np.ndarray
    dilated: np.ndarray
    plus: np.ndarray      # prefix max of d + c s
    minus: np.ndarray     # suffix max of d - c s
    slope: float
    spacing: float

    def tangents(self, guess: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(A, B, F)`` of the tangents at each guessed distance (-inf where no tent is left)."""
        last = len(self.s) - 1
        k = np.clip(np.floor((np.asarray(guess, dtype=float) - self.s[0]) / self.spacing).astype(int), 0, last)
        plateau = self.slope * self.spacing
        ahead, behind = k + 2, k - 1
        a = np.where(ahead <= last, self.minus[np.minimum(ahead, last)] + plateau, -np.inf)
        b = np.where(behind >= 0, self.plus[np.maximum(behind, 0)] + plateau, -np.inf)
        f = np.maximum(self.dilated[k], self.dilated[np.minimum(k + 1, last)])
        return a, b, f

    def upper(self, s: np.ndarray) -> np.ndarray:
        """The tangents at their own guess: ``E(s)``."""
        a, b, f = self.tangents(s)
        s = np.asarray(s, dtype=float)
        return np.maximum(np.maximum(a + self.slope * s, b - self.slope * s), f)


def terrain_profile(route: Route, s_start: float, length: float, terrain: Terrain,
                    spacing: float | None = None, corridor_half_width: float = 0.0,
                    behind: float = 0.0) -> TerrainProfile:
    """Sample terrain along ``route`` from ``s_start - behind`` to ``s_start + length``.

    Distances in the profile are relative to ``s_start``. ``spacing`` defaults to (and
    is capped at) half the DEM resolution. With a corridor, every cross-section also
    samples lateral offsets up to ``corridor_half_width`` on both sides (at the same
    spacing) and keeps the highest value, covering tracking errors and corner cutting.
    """
    if not (length > 0.0 and math.isfinite(length)) or not (behind >= 0.0 and math.isfinite(behind)):
        raise ValueError(f"profile length must be positive and behind >= 0, got {length}, {behind}")
    max_spacing = 0.5 * terrain.resolution
    spacing = max_spacing if spacing is None else min(float(spacing), max_spacing)
    n_back = int(math.ceil(behind / spacing))
    n = int(math.ceil(length / spacing)) + 1
    s = np.arange(-n_back, n) * spacing
    xy = route.point_at(s_start + s)
    centre = terrain.height(xy[:, 0], xy[:, 1])
    if corridor_half_width > 0.0:
        m = int(math.ceil(corridor_half_width / spacing))
        offsets = np.linspace(-corridor_half_width, corridor_half_width, 2 * m + 1)
        hdg = route.heading_at(s_start + s)
        normal = np.column_stack([-np.sin(hdg), np.cos(hdg)])
        px = xy[:, 0, None] + normal[:, 0, None] * offsets[None, :]
        py = xy[:, 1, None] + normal[:, 1, None] * offsets[None, :]
        height = np.maximum(terrain.height(px, py).max(axis=1), centre)
    else:
        height = centre
    curvature = np.abs(route.curvature_at(s_start + s))
    return TerrainProfile(s, np.asarray(height, dtype=float), np.asarray(centre, dtype=float), curvature,
                          spacing)


def route_deviation(old: Route, new: Route, reach: float) -> float:
    """Largest distance [m] from the first ``reach`` metres of ``new`` (its vertices, and
    the point at ``reach``) to the polyline of ``old``."""
    take = new.s <= reach
    points = new.points[take]
    if new.length > reach:
        points = np.vstack([points, new.point_at(reach)])
    a, seg = old.points[:-1], old._seg
    seg_len2 = np.maximum(old._seg_len ** 2, 1e-12)
    rel = points[:, None, :] - a[None, :, :]
    u = np.clip((rel * seg[None, :, :]).sum(axis=2) / seg_len2[None, :], 0.0, 1.0)
    closest = a[None, :, :] + u[:, :, None] * seg[None, :, :]
    return float(np.sqrt(((points[:, None, :] - closest) ** 2).sum(axis=2)).min(axis=1).max())


@dataclass(frozen=True)
class RouteCommand:
    velocity_xy: np.ndarray   # (2,) ENU [m/s]
    yaw_rate: float           # [rad/s]
    course: float             # desired course [rad]
    projection: Projection


def follow_route(route: Route, position_xy: np.ndarray, yaw: float, speed: float, omega_max: float,
                 lookahead: float, yaw_gain: float = 1.0, projection: Projection | None = None) -> RouteCommand:
    """Horizontal part of a setpoint that flies ``speed`` along ``route``, unicycle-style.

    As in the paper, the yaw rate ``omega`` turns the vehicle and the horizontal velocity
    acts along its current yaw: the yaw is steered (P on the error plus the route's
    curvature feed-forward, clipped at ``omega_max``) toward a course that bends back
    onto the route (:func:`desired_course`), so the velocity direction never turns faster
    than ``omega_max``.
    """
    if projection is None:
        projection = route.project(position_xy)
    course = desired_course(projection, lookahead)
    feedforward = float(speed * route.curvature_at(projection.s))
    yaw_rate = commanded_yaw_rate(yaw, course, omega_max, yaw_gain, feedforward)
    velocity = speed * np.array([math.cos(yaw), math.sin(yaw)])
    return RouteCommand(velocity, yaw_rate, course, projection)
