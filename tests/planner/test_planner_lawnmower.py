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
    assert_uniform(route, step, v * horizon, corners=3)  # the 1 m back onto the line, two corners
    assert np.allclose(route[-1, :2], [500.0 - (300.0 - 1.0 - 100.0 - 60.0), 60.0], atol=1e-6)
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
