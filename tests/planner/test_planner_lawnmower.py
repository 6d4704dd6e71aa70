"""Lawnmower baseline: spacing from the camera, coverage of the polygon, serpentine order,
geofence, splitting between UAVs and the route ahead."""
from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from shapely.geometry import LineString

from hedac_planner.lawnmower import (
    LawnmowerPath,
    footprint_width,
    line_spacing,
    longest_axis_angle,
    plan_lawnmower,
    search_polygon,
    serpentine,
    split_area,
    survey_lines,
)
from sar_common.geodesy import wrap_angle
from sar_common.presets import camera_spec

# A convex pentagon with an oblique edge, and a no-fly square inside it.
FLIGHT_AREA = np.array([[0.0, 0.0], [2400.0, 200.0], [2500.0, 1500.0], [1200.0, 2000.0], [100.0, 1700.0]])
NO_FLY = [np.array([[1000.0, 800.0], [1300.0, 800.0], [1300.0, 1100.0], [1000.0, 1100.0]])]
HOME = np.array([-50.0, -80.0])


def test_footprint_and_spacing_from_camera():
    cam = camera_spec("zenmuse_x5s")
    # Image width across track: 64.7 deg at 55 m.
    assert footprint_width(cam, 55.0) == pytest.approx(2 * 55.0 * math.tan(math.radians(64.7) / 2))
    assert footprint_width(cam, 55.0) == pytest.approx(69.67, abs=0.01)
    assert line_spacing(cam, 55.0, 0.2) == pytest.approx(0.8 * footprint_width(cam, 55.0))
    with pytest.raises(ValueError, match="side_overlap"):
        line_spacing(cam, 55.0, 1.0)
    with pytest.raises(ValueError, match="height"):
        footprint_width(cam, -1.0)


def test_lines_along_longest_axis_with_spacing():
    # A 2000 x 600 m rectangle rotated by 30 deg: lines at 30 deg, 600 / 50 -> 12 lines.
    c, s = math.cos(math.radians(30)), math.sin(math.radians(30))
    rect = np.array([[0, 0], [2000, 0], [2000, 600], [0, 600]]) @ np.array([[c, s], [-s, c]])
    area = search_polygon(rect)
    assert abs(float(wrap_angle(2 * (longest_axis_angle(area) - math.radians(30))))) < 1e-9
    lines, angle = survey_lines(area, 50.0)
    assert len(lines) == 12
    offsets = np.array([line.offset for line in lines])
    assert np.allclose(np.diff(offsets), 50.0)
    for line in lines:
        (seg,) = line.segments
        direction = seg[1] - seg[0]
        assert abs(float(wrap_angle(2 * (math.atan2(direction[1], direction[0]) - angle)))) < 1e-9
        assert np.hypot(*direction) == pytest.approx(2000.0, abs=1e-6)
    # A given angle wins over the longest axis.
    lines, angle = survey_lines(area, 50.0, angle=math.radians(120))
    assert angle == pytest.approx(math.radians(120))


@pytest.mark.parametrize("angle", [None, math.radians(75.0)])
def test_lines_cover_polygon(angle):
    spacing = 55.7
    area = search_polygon(FLIGHT_AREA, NO_FLY)
    lines, used = survey_lines(area, spacing, angle)
    segments = shapely.union_all([LineString(seg) for line in lines for seg in line.segments])
    rng = np.random.default_rng(11)
    x_min, y_min, x_max, y_max = area.bounds
    pts = rng.uniform([x_min, y_min], [x_max, y_max], size=(20000, 2))
    pts = pts[shapely.contains_xy(area, pts[:, 0], pts[:, 1])]
    assert len(pts) > 5000
    geoms = shapely.points(pts)
    to_line = shapely.distance(segments, geoms)
    to_edge = shapely.distance(area.boundary, geoms)
    interior = to_edge >= spacing / 2
    # Every interior point is within spacing/2 of a line ...
    assert np.max(to_line[interior]) <= spacing / 2 + 1e-6
    # ... and the lines are centred: across track every point is within spacing/2 of a line.
    across = pts @ np.array([-math.sin(used), math.cos(used)])
    offsets = np.array([line.offset for line in lines])
    assert np.max(np.min(np.abs(across[:, None] - offsets[None, :]), axis=1)) <= spacing / 2 + 1e-6
    assert np.allclose(np.diff(offsets), spacing)
    # Lines stay inside the flyable area (geofence, no-fly zone).
    assert area.buffer(1e-6).covers(segments)


def test_serpentine_order_start_and_geofence():
    spacing = 60.0
    area = search_polygon(FLIGHT_AREA, NO_FLY)
    lines, angle = survey_lines(area, spacing)
    path = serpentine(lines, HOME, area)
    # Starts at the line end nearest home.
    ends = np.array([p for line in (lines[0], lines[-1]) for seg in (line.segments[0], line.segments[-1]) for p in seg])
    assert np.allclose(path[0], ends[np.argmin(np.hypot(*(ends - HOME).T))])
    # The whole pattern, connectors around the no-fly zone included, stays in the area.
    assert area.buffer(1e-3).covers(LineString(path))
    # Consecutive lines are flown in opposite directions.
    along = np.array([math.cos(angle), math.sin(angle)])
    directions = []
    for a, b in zip(path[:-1], path[1:]):
        d = b - a
        if np.hypot(*d) > spacing * 2 and abs(d @ along) > 0.999 * np.hypot(*d):
            directions.append(np.sign(d @ along))
    assert len(directions) >= len(lines)
    lines_flown = [directions[0]]
    for d in directions[1:]:
        if d != lines_flown[-1]:
            lines_flown.append(d)
    assert len(lines_flown) >= len(lines) - 1  # segments split by the hole keep their line's direction


def test_split_between_uavs():
    area = search_polygon(FLIGHT_AREA, NO_FLY)
    angle = longest_axis_angle(area)
    bands = split_area(area, [1.0, 2.0], angle)
    assert bands[1].area / bands[0].area == pytest.approx(2.0, rel=1e-6)
    assert bands[0].intersection(bands[1]).area < 1e-6
    assert bands[0].union(bands[1]).symmetric_difference(area).area < 1e-3
    paths = plan_lawnmower(FLIGHT_AREA, NO_FLY, [60.0, 80.0], HOME)
    assert len(paths) == 2
    for path in paths:
        assert area.buffer(1e-3).covers(LineString(path))
    with pytest.raises(ValueError, match="weights"):
        split_area(area, [1.0, -1.0], angle)


def test_bad_areas_raise():
    with pytest.raises(ValueError, match="3 finite vertices"):
        search_polygon(np.array([[0.0, 0.0], [1.0, 1.0]]))
    with pytest.raises(ValueError, match="empty"):
        search_polygon(np.array([[0, 0], [10, 0], [10, 10], [0, 10.0]]), [np.array([[-1, -1], [11, -1], [11, 11], [-1, 11.0]])])
    with pytest.raises(ValueError, match="spacing"):
        survey_lines(search_polygon(FLIGHT_AREA), 0.0)


def assert_uniform(route: np.ndarray, step: float, length: float, corners: int) -> None:
    """Points every ``step`` of arc length: chords are ``step`` except across a corner."""
    chords = np.hypot(*np.diff(route[:, :2], axis=0).T)
    assert len(chords) == math.ceil(length / step - 1e-9)
    assert np.all(chords <= step + 1e-9)
    assert np.sum(~np.isclose(chords, step)) <= corners
    assert np.sum(chords) > length - corners * step


def test_route_ahead_tracks_progress():
    waypoints = np.array([[0.0, 0.0], [500.0, 0.0], [500.0, 60.0], [0.0, 60.0]])
    path = LawnmowerPath(waypoints, repeat=True)
    assert path.length == pytest.approx(2 * 1060.0)
    v, horizon, step = 10.0, 30.0, 5.0
    # From far away (take-off): the route first goes straight to the start.
    route, progress = path.route_ahead(-200.0, -100.0, 0.0, v * horizon, step, 30.0)
    assert progress == 0.0
    assert np.allclose(route[0, :2], [-200.0, -100.0])
    assert route[0, 2] == pytest.approx(math.atan2(100.0, 200.0))
    assert_uniform(route, step, v * horizon, corners=1)
    # On the path: progress follows the UAV, the route starts at it and turns the corner.
    route, progress = path.route_ahead(400.0, 1.0, 300.0, v * horizon, step, 30.0)
    assert progress == pytest.approx(400.0)
    # Only half a route ahead is searched, and only within the capture radius: a UAV 200 m
    # ahead of the progress point does not make the pattern skip ahead.
    assert path.route_ahead(400.0, 1.0, 200.0, v * horizon, step, 30.0)[1] == pytest.approx(200.0)
    assert path.route_ahead(400.0, 1.0, 200.0, 2 * v * horizon, step, 30.0)[1] == pytest.approx(400.0)
    # 1 m off the line, it rejoins it one route step (5 m) ahead, not at the foot: no kink.
    join = math.hypot(5.0, 1.0)
    assert route[0, 2] == pytest.approx(math.atan2(-1.0, 5.0))
    assert abs(route[1, 1]) < 0.1  # back on the line after one step
    assert_uniform(route, step, v * horizon, corners=3)  # the join, two corners
    assert np.allclose(route[-1, :2], [500.0 - (300.0 - join - 95.0 - 60.0), 60.0], atol=1e-6)
    assert route[-1, 2] == pytest.approx(math.pi)
    # It never goes back, even if the UAV drifts back a little.
    _, again = path.route_ahead(390.0, 0.0, progress, v * horizon, step, 30.0)
    assert again == pytest.approx(progress)
    # At the end the pattern is flown back in reverse; the forward and the reversed
    # stretch coincide there, and the progress stays on the forward one.
    route, progress = path.route_ahead(50.0, 60.0, 1000.0, v * horizon, step, 30.0)
    assert progress == pytest.approx(1010.0)
    assert np.allclose(route[-1, :2], [250.0, 60.0], atol=1e-6)
    assert route[-1, 2] == pytest.approx(0.0)


def test_take_off_crossing_the_pattern_does_not_skip_it():
    """Home lies next to the first line: flying to its far end passes along the line itself."""
    waypoints = np.array([[600.0, 20.0], [-600.0, 20.0], [-600.0, -40.0], [600.0, -40.0]])
    path = LawnmowerPath(waypoints)
    x, y, progress = 0.0, 0.0, 0.0
    v, period = 10.0, 1.0
    joined_at = None
    for _ in range(200):
        route, progress = path.route_ahead(x, y, progress, 300.0, 5.0, 27.0, max_advance=2 * v * period)
        if progress > 0 and joined_at is None:
            joined_at = (x, y, progress)
        x, y = route[2, :2]  # fly one period along the route
    # The pattern is joined at its start (within capture radius + max_advance), not half-way.
    assert joined_at is not None and np.hypot(joined_at[0] - 600.0, joined_at[1] - 20.0) < 27.0 + 20.0
    assert joined_at[2] <= 20.0
    assert progress > 800.0
    # Without the bound the pattern is joined half-way (what max_advance prevents).
    _, skipped = path.route_ahead(450.0, 10.0, 0.0, 300.0, 5.0, 27.0)
    assert skipped == pytest.approx(150.0)
    _, kept = path.route_ahead(450.0, 10.0, 0.0, 300.0, 5.0, 27.0, max_advance=20.0)
    assert kept == 0.0


def test_route_ahead_wraps_and_ends():
    waypoints = np.array([[0.0, 0.0], [100.0, 0.0]])
    cyclic = LawnmowerPath(waypoints, repeat=True)
    route, progress = cyclic.route_ahead(90.0, 0.0, 80.0, 50.0, 5.0, 10.0)
    assert progress == pytest.approx(90.0)
    assert np.allclose(route[-1, :2], [60.0, 0.0])  # 10 m to the end, 40 m back
    once = LawnmowerPath(waypoints, repeat=False)
    route, progress = once.route_ahead(90.0, 0.0, 80.0, 50.0, 5.0, 10.0)
    assert np.allclose(route[-1, :2], [100.0, 0.0])
    assert len(route) == 3
    with pytest.raises(ValueError):
        LawnmowerPath(np.array([[0.0, 0.0]]))


# --- the survey over the search zones, inside the guard's fence --------------------------
# Three zones in a flight area, one of them on the fence line (the first survey waypoint of
# the old layout lay there), one overlapping another, and a no-fly zone cutting a zone.
FENCE = np.array([[-200.0, -200.0], [1800.0, -200.0], [1800.0, 1400.0], [-200.0, 1400.0]])
ZONES = [
    np.array([[1200.0, 800.0], [1800.0, 800.0], [1800.0, 1400.0], [1200.0, 1400.0]]),   # on the fence (NE corner)
    np.array([[100.0, 100.0], [700.0, 100.0], [700.0, 500.0], [100.0, 500.0]]),         # nearest to home
    np.array([[600.0, 300.0], [1000.0, 300.0], [1000.0, 700.0], [600.0, 700.0]]),       # overlaps the second
]
ZONE_NO_FLY = [np.array([[300.0, 250.0], [400.0, 250.0], [400.0, 350.0], [300.0, 350.0]])]
MARGIN = 5.0
CLEARANCE = 10.0


def guard_for(fence: np.ndarray, no_fly: list, margin: float):
    from sar_common.presets import uav_limits
    from sar_common.safety import SafetyLimits, SetpointGuard

    limits = SafetyLimits(35.0, 150.0, fence, margin, tuple(no_fly))
    return SetpointGuard(limits, lambda x, y: np.zeros_like(np.asarray(x, float)), uav_limits("matrice_210_v2"))


def sample_path(path: np.ndarray, step: float = 1.0) -> np.ndarray:
    line = LineString(path)
    return np.array([line.interpolate(d).coords[0] for d in np.arange(0.0, line.length + step, step)])


def test_zone_survey_stays_where_the_guard_lets_it():
    """Every point of the path, connections included, is inside the fence as the guard
    shrinks it (margin) and outside the no-fly zones as it grows them."""
    spacing = 55.7
    (path,) = plan_lawnmower(FENCE, ZONE_NO_FLY, [spacing], np.zeros(2), zones=ZONES, margin=MARGIN,
                             clearance=CLEARANCE)
    guard = guard_for(FENCE, ZONE_NO_FLY, MARGIN)
    pts = sample_path(path)
    assert guard.inside_fence(pts[:, 0], pts[:, 1]).all()
    assert guard.inside_fence(path[:, 0], path[:, 1]).all()
    # ... by the clearance, and no more: the zone on the fence line is surveyed up to it.
    assert shapely.distance(guard._fence.exterior, shapely.points(pts)).min() >= CLEARANCE - 1e-6
    inset = np.array([1800.0, 1400.0]) - MARGIN - CLEARANCE
    assert np.all(path.max(axis=0) <= inset + 1e-6) and np.all(path.max(axis=0) >= inset - spacing / 2)
    # Where the guard lets a UAV fly: at 10 m/s along the path (stop point v h + v^2 / 2 a
    # = 18.9 m ahead) it does not touch the setpoint, but in the last 20 m before a waypoint
    # toward the fence (where the route turns and the controller slows down for the corner).
    line = LineString(path)
    legs = np.diff(path, axis=0)
    ends = np.concatenate([[0.0], np.cumsum(np.hypot(*legs.T))])
    checked = 0
    for d in np.arange(0.0, line.length, 7.0):
        k = min(int(np.searchsorted(ends, d, side="right")) - 1, len(legs) - 1)
        if ends[k + 1] - d < 20.0:
            continue
        p = np.array(line.interpolate(d).coords[0])
        direction = legs[k] / np.hypot(*legs[k])
        result = guard.check(np.array([p[0], p[1], 55.0]), np.array([*(10.0 * direction), 0.0]), 0.0)
        assert not [n for n in result.interventions if n.startswith("geofence")], (p, result.interventions)
        checked += 1
    assert checked > 1000
    with pytest.raises(ValueError, match="margin"):
        plan_lawnmower(FENCE, [], [spacing], np.zeros(2), zones=ZONES, margin=-1.0)
    with pytest.raises(ValueError, match="clearance"):
        plan_lawnmower(FENCE, [], [spacing], np.zeros(2), zones=ZONES, margin=MARGIN, clearance=1e4)


def test_zone_survey_covers_the_zones_and_little_else():
    spacing = 55.7
    (path,) = plan_lawnmower(FENCE, ZONE_NO_FLY, [spacing], np.zeros(2), zones=ZONES, margin=MARGIN)
    allowed = guard_for(FENCE, ZONE_NO_FLY, MARGIN)._fence
    zones = shapely.union_all([shapely.Polygon(z) for z in ZONES]).intersection(allowed)
    line = LineString(path)
    # Coverage: every zone point away from the zone's edge is within spacing/2 of the path.
    rng = np.random.default_rng(3)
    pts = rng.uniform([-200, -200], [1800, 1400], size=(30000, 2))
    pts = pts[shapely.contains_xy(zones, pts[:, 0], pts[:, 1])]
    interior = shapely.distance(zones.boundary, shapely.points(pts)) >= spacing / 2
    assert interior.sum() > 5000
    assert shapely.distance(line, shapely.points(pts[interior])).max() <= spacing / 2 + 1e-6
    # The path is the zones' lines: most of its length lies inside the zones (the flight
    # area is 3.2 km^2, the zones 0.95 km^2; a survey of the flight area would be 70 % outside).
    inside = line.intersection(zones.buffer(1.0)).length
    assert inside / line.length > 0.85
    # Overlapping zones are surveyed once: the lines' total length is about area / spacing.
    assert line.length < 1.25 * zones.area / spacing + 3000.0


def test_zones_in_turn_from_the_nearest():
    spacing = 55.7
    (path,) = plan_lawnmower(FENCE, ZONE_NO_FLY, [spacing], np.zeros(2), zones=ZONES, margin=MARGIN)
    polygons = [shapely.Polygon(z).buffer(-1.0) for z in ZONES]
    pts = sample_path(path, 5.0)
    where = [np.flatnonzero(shapely.contains_xy(p, pts[:, 0], pts[:, 1])) for p in polygons]
    first = [int(w[0]) for w in where]
    # Nearest first: zone 1 (home's), then 2 (next to it), then 0 (across the area) ...
    assert sorted(range(3), key=lambda i: first[i]) == [1, 2, 0]
    assert np.hypot(*pts[first[1]]) < 200.0
    # ... each finished before the next is started (zone 2 less zone 1 is L-shaped: its
    # connections may cross zone 1, which is done by then).
    assert where[1][-1] < where[0][0] and where[2][-1] < where[0][0]
    assert shapely.contains_xy(polygons[2].difference(polygons[1]), *pts[where[1][-1] + 1 :].T).any()
    assert not shapely.contains_xy(polygons[2].difference(polygons[1]), *pts[: first[2]].T).any()


def test_zones_split_between_uavs_by_area_rate():
    spacings, speeds = [55.7, 80.0], [10.0, 8.0]
    rates = [s * v for s, v in zip(spacings, speeds)]
    paths = plan_lawnmower(FENCE, ZONE_NO_FLY, spacings, np.zeros(2), weights=rates, zones=ZONES, margin=MARGIN,
                           clearance=CLEARANCE)
    assert len(paths) == 2
    guard = guard_for(FENCE, ZONE_NO_FLY, MARGIN)
    for path in paths:
        pts = sample_path(path)
        assert guard.inside_fence(pts[:, 0], pts[:, 1]).all()
    # Every UAV gets a share of every zone, and they finish at about the same time.
    for zone in ZONES:
        poly = shapely.Polygon(zone).buffer(-1.0)
        assert all(LineString(p).intersection(poly).length > 200.0 for p in paths)
    times = [LineString(p).length / v for p, v in zip(paths, speeds)]
    assert max(times) / min(times) < 1.3
    # Together they cover the zones at each one's own spacing.
    allowed = guard._fence
    zones = shapely.union_all([shapely.Polygon(z) for z in ZONES]).intersection(allowed)
    both = shapely.union_all([LineString(p).buffer(s / 2) for p, s in zip(paths, spacings)])
    assert zones.buffer(-max(spacings)).difference(both).area < 0.01 * zones.area


def test_survey_without_zones_is_the_flight_area_and_bad_zones_raise():
    (whole,) = plan_lawnmower(FENCE, [], [55.7], np.zeros(2), margin=MARGIN)
    assert LineString(whole).length > 2e6 / 55.7  # 3.2 km^2 of lines
    with pytest.raises(ValueError, match="no search zone"):
        plan_lawnmower(FENCE, [], [55.7], np.zeros(2), zones=[ZONES[0] + 5000.0], margin=MARGIN)
    with pytest.raises(ValueError, match="3 finite vertices"):
        plan_lawnmower(FENCE, [], [55.7], np.zeros(2), zones=[np.zeros((2, 2))], margin=MARGIN)


def test_per_uav_goal_heights_set_each_spacing():
    from hedac_planner.lawnmower import LawnmowerSurvey

    cam = camera_spec("zenmuse_x5s")
    spacings = [line_spacing(cam, h, 0.2) for h in (55.0, 80.0)]
    survey = LawnmowerSurvey(["uav0", "uav1"], spacings, [10.0, 10.0], FENCE, [], [ZONES[1]], MARGIN)
    for uav, spacing in zip(("uav0", "uav1"), spacings):
        path = survey.waypoints[uav]
        # Consecutive long lines of one UAV lie one of its spacings apart.
        legs = np.diff(path, axis=0)
        short = np.hypot(*legs.T) < spacing * 1.01
        assert np.median(np.hypot(*legs[short].T)) == pytest.approx(spacing, rel=0.02)
    assert survey.trackers["uav1"].capture_radius == pytest.approx(spacings[1] / 2)


def test_unreachable_waypoint_is_skipped_not_a_stall():
    """A wall at x = 300 holds the UAV back (as the guard would): the point beyond it is
    skipped after the bound with a warning, and the survey goes on."""
    from hedac_planner.lawnmower import SurveyTracker

    waypoints = np.array([[0.0, 0.0], [400.0, 0.0], [400.0, 60.0], [0.0, 60.0], [0.0, 120.0], [400.0, 120.0]])
    v, period = 10.0, 1.0
    tracker = SurveyTracker(LawnmowerPath(waypoints, repeat=False), v, 27.0, reach_factor=2.0, reach_slack=30.0)
    x, y, warnings, t_warn, track = 0.0, 0.0, [], None, []
    for k in range(400):
        route, warning = tracker.step(k * period, x, y, 300.0, 5.0, 2 * v * period)
        if warning:
            warnings.append(warning)
            t_warn = t_warn or k * period
        x, y = route[min(2, len(route) - 1), :2]  # one period at full speed along the route
        x = min(x, 300.0)  # the wall
        track.append((x, y))
    # The three waypoints behind the wall, each once, in order; nothing else.
    assert len(warnings) == 3, warnings
    for warning, point in zip(warnings, ("(400, 0)", "(400, 60)", "(400, 120)")):
        assert warning.startswith(f"waypoint {point} not reached") and "skipped" in warning
    # Stuck at x = 300 from t ~ 30 s, 100 m short: bound 2 x 10 s + 30 s.
    assert 60.0 <= t_warn <= 90.0
    # The lines are flown up to the wall: back on y = 60 after the skip, to its far end.
    assert min(abs(px) + abs(py - 60.0) for px, py in track) < 5.0
    assert y == pytest.approx(120.0, abs=1.0) and x == pytest.approx(300.0, abs=1.0)
    assert tracker.progress == pytest.approx(LawnmowerPath(waypoints, repeat=False).length)
    # A UAV that follows the pattern is never skipped ahead.
    free = SurveyTracker(LawnmowerPath(waypoints, repeat=False), v, 27.0)
    x, y = 0.0, 0.0
    for k in range(200):
        route, warning = free.step(k * period, x, y, 300.0, 5.0, 2 * v * period)
        assert warning is None
        x, y = route[min(2, len(route) - 1), :2]
    assert free.skipped == 0
