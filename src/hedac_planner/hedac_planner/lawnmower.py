"""Boustrophedon (lawnmower) survey: the baseline an operator would fly with QGroundControl
or DJI Pilot over the same flight area.

- Lines run along the flight area's longest axis (the long side of its minimum rotated
  rectangle) or at a given ENU angle (0 = east, counter-clockwise).
- Line spacing = footprint width across track x (1 - side overlap). Camera convention:
  the image width (``CameraSpec.horizontal_fov``) lies across track, so at height ``h``
  the nadir footprint is ``2 h tan(horizontal_fov / 2)`` wide.
- Lines are centred on the area (first and last at most spacing/2 from its extremes)
  and clipped to the flight area minus the no-fly zones, exactly like a survey tool
  clips its transects to the polygon, so the pattern never leaves the geofence. Every
  point of the area that is at least spacing/2 from its boundary is within spacing/2 of
  a line; in the boundary band next to edges that are oblique to the lines, the clipped
  transect ends leave small slivers (as in QGroundControl without turnaround).
- Lines are flown in serpentine order starting from the end nearest the home point;
  consecutive segments are joined straight, or, where that would cross a no-fly zone or
  leave a non-convex area, by the shortest path through the area's vertices.
- With several UAVs the lines are split between them: the area is cut across the lines
  into contiguous bands with areas proportional to each UAV's area rate (line spacing x
  speed, so they finish together), each band gets lines at its UAV's spacing, flown in
  serpentine order from the band's end nearest the home point.

:class:`LawnmowerPath` turns a waypoint list into the route ahead of the UAV (same
``(x, y, heading)`` rows as :func:`hedac_planner.route.predict_route`), keeping track of the
progress along the path. By default the pattern repeats (flown back in reverse) when done.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra
from shapely.geometry import LineString, Polygon
from shapely.geometry.base import BaseGeometry

from sar_common.presets import CameraSpec
from sar_common.safety import allowed_area


def parse_line_angle(text: str) -> float | None:
    """'auto' -> None (longest axis); otherwise ENU degrees (0 = east, CCW) -> radians."""
    text = str(text).strip().lower()
    if text == "auto":
        return None
    try:
        value = float(text)
    except ValueError as exc:
        raise ValueError(f"parameter 'line_angle' must be 'auto' or an angle in degrees, got {text!r}") from exc
    if not math.isfinite(value):
        raise ValueError(f"parameter 'line_angle' must be finite, got {text!r}")
    return math.radians(value)


def per_uav(name: str, values: list, count: int) -> list:
    """One entry per UAV id; a single entry stands for every UAV."""
    values = list(values) * count if len(values) == 1 else list(values)
    if len(values) != count:
        raise ValueError(f"parameter '{name}' has {len(values)} entries for {count} UAV ids")
    return values


def footprint_width(camera: CameraSpec, height: float) -> float:
    """Across-track width [m] of the nadir footprint at ``height`` [m] above ground."""
    if not (math.isfinite(height) and height > 0):
        raise ValueError(f"lawnmower: height must be finite and > 0, got {height}")
    return 2.0 * height * math.tan(camera.horizontal_fov / 2.0)


def line_spacing(camera: CameraSpec, height: float, side_overlap: float) -> float:
    """Distance [m] between adjacent survey lines."""
    if not (math.isfinite(side_overlap) and 0.0 <= side_overlap < 1.0):
        raise ValueError(f"lawnmower: side_overlap must be in [0, 1), got {side_overlap}")
    return footprint_width(camera, height) * (1.0 - side_overlap)


def search_polygon(flight_area: np.ndarray | BaseGeometry, no_fly_zones: list | tuple = ()) -> BaseGeometry:
    """The flyable area: flight area polygon minus the no-fly zones (shapely geometry)."""
    if isinstance(flight_area, BaseGeometry):
        area = flight_area
    else:
        vertices = np.asarray(flight_area, float).reshape(-1, 2)
        if len(vertices) < 3 or not np.isfinite(vertices).all():
            raise ValueError(f"search area: the flight area needs at least 3 finite vertices, got {len(vertices)}")
        area = Polygon(vertices)
    if not area.is_valid:
        area = shapely.make_valid(area)
    for zone in no_fly_zones:
        if not isinstance(zone, BaseGeometry):
            vertices = np.asarray(zone, float).reshape(-1, 2)
            if len(vertices) < 3:
                raise ValueError(f"search area: a no-fly zone needs at least 3 vertices, got {len(vertices)}")
            zone = Polygon(vertices)
        area = area.difference(shapely.make_valid(zone))
    if area.is_empty or area.area <= 0.0:
        raise ValueError("search area: the flight area (minus no-fly zones) is empty")
    return area


def longest_axis_angle(area: BaseGeometry) -> float:
    """ENU angle [rad] of the long side of the minimum rotated rectangle of ``area``."""
    rect = np.asarray(area.minimum_rotated_rectangle.exterior.coords)
    edges = np.diff(rect[:3], axis=0)
    longest = edges[np.argmax(np.hypot(edges[:, 0], edges[:, 1]))]
    return math.atan2(longest[1], longest[0])


@dataclass(frozen=True)
class SurveyLine:
    """One survey line: its index across track and its clipped segments, west-to-east in
    the line frame (ordered by along-track coordinate), each a (2, 2) array of endpoints."""

    index: int
    offset: float
    segments: tuple[np.ndarray, ...]


def _rotation(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s], [s, c]])


def survey_lines(area: BaseGeometry, spacing: float, angle: float | None = None) -> tuple[list[SurveyLine], float]:
    """Lines clipped to ``area`` and the angle used [rad] (longest axis when ``angle`` is None)."""
    if not (math.isfinite(spacing) and spacing > 0):
        raise ValueError(f"lawnmower: line spacing must be finite and > 0, got {spacing}")
    if area.is_empty:
        raise ValueError("lawnmower: no area to lay survey lines over")
    if angle is None:
        angle = longest_axis_angle(area)
    if not math.isfinite(angle):
        raise ValueError(f"lawnmower: line angle must be finite, got {angle}")
    rot = _rotation(angle)
    # Line frame: x' along track, y' across track.
    local = shapely.transform(area, lambda xy: xy @ rot)
    x_min, y_min, x_max, y_max = local.bounds
    width = y_max - y_min
    n_lines = max(1, int(math.ceil(width / spacing - 1e-9)))
    first = y_min + 0.5 * (width - (n_lines - 1) * spacing)
    lines = []
    for i in range(n_lines):
        offset = first + i * spacing
        chord = LineString([(x_min - 1.0, offset), (x_max + 1.0, offset)]).intersection(local)
        parts = [g for g in getattr(chord, "geoms", [chord]) if isinstance(g, LineString) and g.length > 1e-6]
        segments = []
        for part in parts:
            xs = np.asarray(part.coords)[:, 0]
            segments.append((xs.min(), xs.max()))
        segments.sort()
        world = tuple(np.array([[a, offset], [b, offset]]) @ rot.T for a, b in segments)
        if world:
            lines.append(SurveyLine(index=i, offset=offset, segments=world))
    return lines, angle


class _Connector:
    """Shortest flyable connection between two points of the area (visibility graph)."""

    def __init__(self, area: BaseGeometry) -> None:
        scale = max(1.0, math.sqrt(area.area))
        self.area = area.buffer(1e-6 * scale)
        shapely.prepare(self.area)
        rings = []
        for poly in getattr(area, "geoms", [area]):
            if isinstance(poly, Polygon):
                rings.append(np.asarray(poly.exterior.coords)[:-1])
                rings.extend(np.asarray(r.coords)[:-1] for r in poly.interiors)
        self.vertices = np.concatenate(rings) if rings else np.zeros((0, 2))
        self._graph: np.ndarray | None = None

    def _visible(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Whether the segments a[i] -> b[i] lie inside the area."""
        lines = shapely.linestrings(np.stack([a, b], axis=1))
        return shapely.covers(self.area, lines)

    def connect(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Intermediate waypoints (K, 2) between a and b (empty when the straight line is fine)."""
        if self._visible(a[None], b[None])[0] or len(self.vertices) == 0:
            return np.zeros((0, 2))
        nodes = np.vstack([a, b, self.vertices])
        n = len(nodes)
        i, j = np.triu_indices(n, k=1)
        visible = self._visible(nodes[i], nodes[j])
        i, j = i[visible], j[visible]
        weights = np.hypot(*(nodes[i] - nodes[j]).T)
        graph = csr_matrix((np.concatenate([weights, weights]), (np.concatenate([i, j]), np.concatenate([j, i]))), shape=(n, n))
        _, predecessors = dijkstra(graph, indices=0, return_predecessors=True)
        if predecessors[1] < 0:
            return np.zeros((0, 2))  # not connected inside the area: fly straight
        chain = []
        k = predecessors[1]
        while k != 0:
            chain.append(nodes[k])
            k = predecessors[k]
        return np.array(chain[::-1]).reshape(-1, 2)


def serpentine(lines: list[SurveyLine], home: np.ndarray, area: BaseGeometry) -> np.ndarray:
    """Waypoints (M, 2) flying ``lines`` in boustrophedon order from the end nearest ``home``."""
    if not lines:
        raise ValueError("lawnmower: no survey line to fly")
    home = np.asarray(home, dtype=float).reshape(2)
    ordered = sorted(lines, key=lambda line: line.index)
    candidates = [
        (ordered, False), (ordered, True), (ordered[::-1], False), (ordered[::-1], True),
    ]

    def start_point(seq: list[SurveyLine], reverse_first: bool) -> np.ndarray:
        segs = seq[0].segments
        return segs[-1][1] if reverse_first else segs[0][0]

    seq, reverse_first = min(candidates, key=lambda c: float(np.hypot(*(start_point(*c) - home))))
    connector = _Connector(area)
    points: list[np.ndarray] = []
    for k, line in enumerate(seq):
        backwards = reverse_first != (k % 2 == 1)
        segs = [s[::-1] for s in line.segments[::-1]] if backwards else list(line.segments)
        for seg in segs:
            if points:
                points.extend(connector.connect(points[-1], seg[0]))
            points.extend([seg[0], seg[1]])
    path = np.array(points)
    keep = np.concatenate([[True], np.hypot(*np.diff(path, axis=0).T) > 1e-9])
    return path[keep]


def split_area(area: BaseGeometry, weights: list[float], angle: float) -> list[BaseGeometry]:
    """Contiguous bands across the lines (at ``angle``) with areas proportional to ``weights``."""
    weights = np.asarray(weights, dtype=float)
    if weights.size < 1 or not np.all(np.isfinite(weights)) or np.any(weights <= 0):
        raise ValueError(f"lawnmower: band weights must be positive and finite, got {weights.tolist()}")
    rot = _rotation(angle)
    local = shapely.transform(area, lambda xy: xy @ rot)
    x_min, y_min, x_max, y_max = local.bounds
    targets = np.cumsum(weights)[:-1] / weights.sum() * local.area
    cuts = [y_min]
    for target in targets:
        lo, hi = cuts[-1], y_max
        for _ in range(60):  # bisection on the area below the cut
            mid = 0.5 * (lo + hi)
            if shapely.clip_by_rect(local, x_min - 1, y_min - 1, x_max + 1, mid).area < target:
                lo = mid
            else:
                hi = mid
        cuts.append(0.5 * (lo + hi))
    cuts.append(y_max)
    inverse = rot.T
    return [
        shapely.transform(shapely.clip_by_rect(local, x_min - 1, a, x_max + 1, b), lambda xy: xy @ inverse)
        for a, b in zip(cuts[:-1], cuts[1:])
    ]


def _zone_regions(area: BaseGeometry, zones: list | tuple, min_area: float) -> list[BaseGeometry]:
    """The parts of the zones inside ``area``, each zone less the zones listed before it
    (overlaps are surveyed once); parts smaller than ``min_area`` are dropped."""
    regions: list[BaseGeometry] = []
    covered: BaseGeometry | None = None
    for zone in zones:
        if not isinstance(zone, BaseGeometry):
            vertices = np.asarray(zone, float).reshape(-1, 2)
            if len(vertices) < 3 or not np.isfinite(vertices).all():
                raise ValueError(f"lawnmower: a search zone needs at least 3 finite vertices, got {len(vertices)}")
            zone = Polygon(vertices)
        part = shapely.make_valid(zone).intersection(area)
        if covered is not None:
            part = part.difference(covered)
        covered = part if covered is None else covered.union(part)
        polygons = [g for g in getattr(part, "geoms", [part]) if isinstance(g, Polygon) and g.area >= min_area]
        if polygons:
            regions.append(shapely.union_all(polygons))
    return regions


def plan_lawnmower(
    flight_area: np.ndarray | BaseGeometry,
    no_fly_zones: list | tuple,
    spacings: list[float],
    home: np.ndarray,
    angle: float | None = None,
    weights: list[float] | None = None,
    zones: list | tuple = (),
    margin: float = 0.0,
    clearance: float = 0.0,
) -> list[np.ndarray]:
    """Waypoint lists (one (M, 2) array per UAV, with its line spacing) of the survey.

    The survey covers the search ``zones`` (where the prior is), or the whole flyable
    area when there are none. Everything is laid out inside the area the setpoint guard
    allows (:func:`sar_common.safety.allowed_area`: the fence shrunk by ``margin``, the
    no-fly zones grown by it) and a further ``clearance`` inside it, so that no waypoint
    or connection lies where the guard intervenes (it brakes a UAV whose stop point would
    leave that area: about ``v h + v^2 / 2 a`` ahead).
    Each zone gets its own lines (along its longest axis, or ``angle``); the zones are
    flown one after the other, always the nearest of those left next (from ``home`` first).

    With several UAVs each zone is split across its lines into contiguous bands whose
    areas are proportional to ``weights`` (default: the spacings; pass spacing x speed so
    that they finish together); UAV ``j`` flies band ``j`` of every zone.
    """
    if not (math.isfinite(margin) and margin >= 0.0 and math.isfinite(clearance) and clearance >= 0.0):
        raise ValueError(f"lawnmower: geofence margin ({margin}) and clearance ({clearance}) must be finite and >= 0")
    if not spacings:
        raise ValueError("lawnmower: no UAV (no line spacing) to plan for")
    if margin > 0.0:
        if isinstance(flight_area, BaseGeometry):
            raise ValueError("lawnmower: a geofence margin needs the flight area as vertices")
        area: BaseGeometry = allowed_area(np.asarray(flight_area, float).reshape(-1, 2),
                                          [np.asarray(z, float).reshape(-1, 2) for z in no_fly_zones], margin)
    else:
        area = search_polygon(flight_area, no_fly_zones)
    if clearance > 0.0:
        area = area.buffer(-clearance)
        if area.is_empty:
            raise ValueError(f"lawnmower: a clearance of {clearance:g} m inside the fence leaves no area")
        if area.geom_type != "Polygon":  # as the guard: the largest part
            area = max(area.geoms, key=lambda g: g.area)
    smallest = min(spacings)
    regions = _zone_regions(area, zones, 0.25 * smallest * smallest) if len(zones) else [area]
    if not regions:
        raise ValueError(f"lawnmower: no search zone lies inside the flight area (fence inset by {margin:g} m)")
    weights = list(weights or spacings)
    if len(weights) != len(spacings):
        raise ValueError(f"lawnmower: {len(weights)} weights for {len(spacings)} UAVs")
    # pieces[j]: (region, line angle) flown by UAV j
    pieces: list[list[tuple[BaseGeometry, float]]] = [[] for _ in spacings]
    for region in regions:
        region_angle = longest_axis_angle(region) if angle is None else angle
        bands = [region] if len(spacings) == 1 else split_area(region, weights, region_angle)
        for j, band in enumerate(bands):
            if not band.is_empty and band.area > 0.0:
                pieces[j].append((band, region_angle))
    connector = _Connector(area)
    paths = []
    for spacing, todo in zip(spacings, pieces):
        position = np.asarray(home, dtype=float).reshape(2)
        points: list[np.ndarray] = []
        todo = list(todo)
        while todo:
            nearest = min(range(len(todo)), key=lambda i: todo[i][0].distance(shapely.Point(position)))
            band, band_angle = todo.pop(nearest)
            lines, _ = survey_lines(band, spacing, band_angle)
            if not lines:
                continue
            zone_path = serpentine(lines, position, area)
            if points:
                points.extend(connector.connect(points[-1], zone_path[0]))
            points.extend(zone_path)
            position = zone_path[-1]
        if not points:
            raise ValueError("lawnmower: a UAV's share of the zones holds no survey line (zones too small for the UAVs)")
        path = np.array(points)
        keep = np.concatenate([[True], np.hypot(*np.diff(path, axis=0).T) > 1e-9])
        paths.append(path[keep])
    return paths


class LawnmowerPath:
    """A waypoint polyline flown at constant spacing, with progress tracking."""

    def __init__(self, waypoints: np.ndarray, repeat: bool = True) -> None:
        waypoints = np.asarray(waypoints, dtype=float).reshape(-1, 2)
        if len(waypoints) < 2 or not np.isfinite(waypoints).all():
            raise ValueError("lawnmower path needs at least two finite waypoints")
        self.repeat = repeat
        if repeat:  # fly the pattern back in reverse, then again: a closed cycle
            waypoints = np.vstack([waypoints, waypoints[-2::-1]])
        self.points = waypoints
        self.s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(waypoints, axis=0).T))])
        self.length = float(self.s[-1])
        if self.length <= 0:
            raise ValueError("lawnmower path has zero length")

    def point_at(self, s: np.ndarray | float) -> np.ndarray:
        """Points (N, 2) at arc lengths s (wrapped when repeating, clamped otherwise)."""
        s = np.atleast_1d(np.asarray(s, dtype=float))
        s = np.mod(s, self.length) if self.repeat else np.clip(s, 0.0, self.length)
        return np.column_stack([np.interp(s, self.s, self.points[:, 0]), np.interp(s, self.s, self.points[:, 1])])

    def project(self, x: float, y: float, s_from: float, s_to: float) -> tuple[float, float]:
        """Arc length in [s_from, s_to] of the path point nearest (x, y), and its distance."""
        samples = np.unique(np.concatenate([[s_from, s_to], self._vertex_arcs(s_from, s_to)]))
        if len(samples) < 2:  # an empty window (at the end, or no advance allowed): the point itself
            point = self.point_at(s_from)[0]
            return float(s_from), float(math.hypot(point[0] - x, point[1] - y))
        a = self.point_at(samples[:-1])
        b = self.point_at(samples[1:])
        d = b - a
        seg_len2 = np.einsum("ij,ij->i", d, d)
        p = np.array([x, y])
        with np.errstate(invalid="ignore", divide="ignore"):
            t = np.clip(np.einsum("ij,ij->i", p - a, d) / seg_len2, 0.0, 1.0)
        t = np.where(seg_len2 > 0, t, 0.0)
        foot = a + t[:, None] * d
        dist = np.hypot(*(foot - p).T)
        # Where the pattern folds back onto itself (the reversed repeat) two stretches are
        # equally near: the earliest is where the UAV is.
        k = int(np.flatnonzero(dist <= dist.min() + 1e-6)[0])
        return float(samples[k] + t[k] * (samples[k + 1] - samples[k])), float(dist[k])

    def _vertex_arcs(self, s_from: float, s_to: float) -> np.ndarray:
        if not self.repeat:
            return self.s[(self.s > s_from) & (self.s < s_to)]
        laps = np.arange(math.floor(s_from / self.length), math.floor(s_to / self.length) + 1)
        arcs = (self.s[None, :] + laps[:, None] * self.length).ravel()
        return arcs[(arcs > s_from) & (arcs < s_to)]

    def route_ahead(
        self,
        x: float,
        y: float,
        progress: float,
        length: float,
        spacing: float,
        capture_radius: float,
        max_advance: float | None = None,
    ) -> tuple[np.ndarray, float]:
        """Route (N, 3) of x, y, heading from the UAV at (x, y), and the updated progress.

        Row 0 is the UAV; the heading of row k >= 1 is the direction of the step that ends
        there, row 0 carries the first step's direction.

        Progress is the arc length reached: it advances to the UAV's projection on the
        path at most ``max_advance`` ahead (default half a route; the node passes twice
        the distance the UAV can fly in a planning period), if the UAV is within
        ``capture_radius`` of it. A UAV off the path (taking off, or crossing the pattern
        on its way to the start) thus first flies to the progress point, and no part of
        the pattern is skipped. The route starts at the UAV and follows the path at
        ``spacing`` for ``length``; a UAV on the pattern rejoins it ``max(2 d, spacing)``
        ahead of its projection (``d`` its distance off the path), a UAV off it flies to the
        progress point first.
        """
        if max_advance is None:
            max_advance = 0.5 * length
        values = (x, y, progress, length, spacing, capture_radius, max_advance)
        if not all(math.isfinite(v) for v in values):
            raise ValueError(f"lawnmower route_ahead: non-finite input {values}")
        if length <= 0 or spacing <= 0 or max_advance < 0:
            raise ValueError(
                f"lawnmower route_ahead: need length ({length}), spacing ({spacing}) > 0 and max_advance "
                f"({max_advance}) >= 0"
            )
        window = min(max_advance, self.length) if self.repeat else max_advance
        s_proj, dist = self.project(x, y, progress, progress + window)
        if dist <= capture_radius:
            progress = max(progress, s_proj)
        if self.repeat:
            progress = math.fmod(progress, self.length)
        else:
            progress = min(progress, self.length)
        start = np.array([x, y])
        ahead_end = progress + length if self.repeat else min(progress + length, self.length)
        join = progress
        off = float(np.hypot(*(self.point_at(progress)[0] - start)))
        if off <= capture_radius:
            # On the pattern: rejoin it ahead (about 30 degrees at most), not at the foot, so
            # that the route has no kink at the UAV (a kink is a curvature the controllers
            # slow down for, and a back-and-forth across the line).
            join = min(progress + max(2.0 * off, spacing), ahead_end)
        arcs = np.concatenate([[join], self._vertex_arcs(join, ahead_end), [ahead_end]])
        polyline = np.vstack([start, self.point_at(arcs)])
        # Resample the polyline (UAV -> progress point -> path) at uniform spacing.
        seg = np.hypot(*np.diff(polyline, axis=0).T)
        cum = np.concatenate([[0.0], np.cumsum(seg)])
        total = min(cum[-1], length)
        n = max(1, int(math.ceil(total / spacing - 1e-9)))
        s = np.linspace(0.0, total, n + 1)
        pts = np.column_stack([np.interp(s, cum, polyline[:, 0]), np.interp(s, cum, polyline[:, 1])])
        d = np.diff(pts, axis=0)
        headings = np.arctan2(d[:, 1], d[:, 0])
        # Row k >= 1: the direction flown on the step ending at it (as predict_route);
        # row 0: the direction the UAV is to fly now.
        headings = np.concatenate([headings[:1], headings]) if len(headings) else np.zeros(1)
        return np.column_stack([pts, headings]), progress


class SurveyTracker:
    """One UAV's progress along its survey, with the skip of a waypoint it cannot reach.

    :meth:`step` gives the route ahead (:meth:`LawnmowerPath.route_ahead`). Whenever the
    progress moves, a deadline is set for the next waypoint: the time to fly there straight
    at full speed, times ``reach_factor``, plus ``reach_slack`` seconds. When the progress
    has not moved by the deadline (the waypoint cannot be reached: the guard holds the UAV
    back, or the way is blocked), the waypoint is skipped: the progress jumps to it, and
    until the UAV is back on the pattern it may rejoin anywhere on the leg that follows
    (where it is held back, e.g. alongside an obstacle). :meth:`step` then returns a warning,
    so that the survey goes on instead of stalling.
    """

    def __init__(self, path: LawnmowerPath, speed: float, capture_radius: float,
                 reach_factor: float = 2.0, reach_slack: float = 30.0) -> None:
        values = (speed, capture_radius, reach_factor, reach_slack)
        if not (all(math.isfinite(v) for v in values) and speed > 0 and capture_radius > 0
                and reach_factor >= 1.0 and reach_slack >= 0.0):
            raise ValueError(f"survey tracker: need speed, capture_radius > 0, reach_factor >= 1, reach_slack >= 0; "
                             f"got {values}")
        self.path = path
        self.speed = float(speed)
        self.capture_radius = float(capture_radius)
        self.reach_factor = float(reach_factor)
        self.reach_slack = float(reach_slack)
        self.progress = 0.0
        self.deadline: float | None = None
        self.skipped = 0
        self._rejoin_end: float | None = None  # after a skip: the end of the leg it may rejoin on

    def next_waypoint_arc(self, progress: float) -> float:
        """Arc length of the first waypoint after ``progress`` (wrapping when repeating)."""
        later = self.path.s[self.path.s > progress + 1e-6]
        if len(later):
            return float(later[0])
        return 0.0 if self.path.repeat else self.path.length

    def _bound(self, t: float, x: float, y: float) -> float:
        target = self.path.point_at(self.next_waypoint_arc(self.progress))[0]
        return t + self.reach_factor * math.hypot(target[0] - x, target[1] - y) / self.speed + self.reach_slack

    def step(self, t: float, x: float, y: float, length: float, spacing: float,
             max_advance: float) -> tuple[np.ndarray, str | None]:
        """Route (N, 3) from the UAV at (x, y) at time ``t`` [s], and a warning when a
        waypoint was skipped (None otherwise)."""
        if not math.isfinite(t):
            raise ValueError(f"survey tracker: non-finite time {t}")
        advance = max_advance
        if self._rejoin_end is not None:
            advance = max(advance, (self._rejoin_end - self.progress) % (self.path.length + 1e-9))
        route, progress = self.path.route_ahead(x, y, self.progress, length, spacing, self.capture_radius,
                                                max_advance=advance)
        moved = progress != self.progress
        self.progress = progress
        if moved or self.deadline is None:
            if moved:
                self._rejoin_end = None
            self.deadline = self._bound(t, x, y)
            return route, None
        skipped = self.next_waypoint_arc(self.progress)
        if t <= self.deadline or skipped == self.progress:  # in time, or the survey's end (nothing left)
            return route, None
        target = self.path.point_at(skipped)[0]
        self.progress = skipped
        self._rejoin_end = self.next_waypoint_arc(skipped)
        self.skipped += 1
        self.deadline = self._bound(t, x, y)
        route, _ = self.path.route_ahead(x, y, self.progress, length, spacing, self.capture_radius, max_advance=0.0)
        warning = (f"waypoint ({target[0]:.0f}, {target[1]:.0f}) not reached in time (UAV at ({x:.0f}, {y:.0f})): "
                   f"skipped (skipped so far: {self.skipped})")
        return route, warning


class LawnmowerSurvey:
    """The lawnmower planner's core, for the node and the in-process core loop alike: the
    survey laid out once per search area (:func:`plan_lawnmower` over the zones, inside the
    guard's inset fence, balanced by area rate = spacing x speed), and per epoch each UAV's
    route ahead from its :class:`SurveyTracker`."""

    def __init__(
        self,
        uav_ids: list[str],
        spacings: list[float],
        speeds: list[float],
        flight_area: np.ndarray,
        no_fly_zones: list[np.ndarray],
        zones: list[np.ndarray],
        margin: float,
        angle: float | None = None,
        repeat: bool = True,
        reach_factor: float = 2.0,
        reach_slack: float = 30.0,
        home: np.ndarray | None = None,
        clearance: float = 0.0,
    ) -> None:
        if not (len(uav_ids) == len(spacings) == len(speeds)) or not uav_ids:
            raise ValueError(f"lawnmower: {len(uav_ids)} UAVs, {len(spacings)} spacings, {len(speeds)} speeds")
        self.uav_ids = list(uav_ids)
        self.speeds = dict(zip(uav_ids, (float(v) for v in speeds)))
        rates = [s * v for s, v in zip(spacings, speeds)]
        home = np.zeros(2) if home is None else np.asarray(home, float)
        self.waypoints = dict(zip(uav_ids, plan_lawnmower(flight_area, no_fly_zones, list(spacings), home, angle,
                                                           rates, zones=zones, margin=margin,
                                                           clearance=clearance)))
        self.trackers = {
            u: SurveyTracker(LawnmowerPath(self.waypoints[u], repeat=repeat), self.speeds[u], 0.5 * s,
                             reach_factor, reach_slack)
            for u, s in zip(uav_ids, spacings)
        }

    def routes(self, t: float, states: dict[str, tuple[float, float]], route_horizon: float, route_step: float,
               planning_period: float) -> tuple[dict[str, np.ndarray], list[str]]:
        """Per UAV the route (N, 3) for the next ``route_horizon`` s at full speed, points
        every ``route_step`` s; and the warnings of skipped waypoints. Progress may advance
        by twice what the UAV flies in a planning period (margin for the tracking)."""
        routes, warnings = {}, []
        for uav_id, (x, y) in states.items():
            v = self.speeds[uav_id]
            routes[uav_id], warning = self.trackers[uav_id].step(t, x, y, v * route_horizon, v * route_step,
                                                                 2.0 * v * planning_period)
            if warning:
                warnings.append(f"{uav_id}: {warning}")
        return routes, warnings
