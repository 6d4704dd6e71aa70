"""Route projection, heading/curvature, yaw-rate law, terrain profile and envelope."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sar_common.grid import GridSpec

from mpc_controller.route_tracking import (
    Route, Terrain, commanded_yaw_rate, desired_course, follow_route, running_max, terrain_profile,
)


def circle_route(radius: float = 100.0, n: int = 400) -> Route:
    a = np.linspace(0.0, 1.5 * math.pi, n)
    pts = np.column_stack([radius * np.sin(a), radius * (1 - np.cos(a))])
    return Route(pts, a)


def test_arc_length_heading_curvature_of_a_circle():
    r = circle_route(100.0)
    assert r.length == pytest.approx(1.5 * math.pi * 100.0, rel=1e-3)
    s = np.array([10.0, 100.0, 300.0])
    np.testing.assert_allclose(r.heading_at(s), s / 100.0, atol=1e-3)
    np.testing.assert_allclose(r.curvature_at(s), 0.01, rtol=1e-3)
    p = r.point_at(100.0)
    np.testing.assert_allclose(p, [100 * math.sin(1.0), 100 * (1 - math.cos(1.0))], atol=0.05)


def test_projection_lateral_error_sign_and_extensions():
    r = Route(np.array([[0.0, 0.0], [100.0, 0.0]]))
    left = r.project(np.array([40.0, 3.0]))
    assert left.s == pytest.approx(40.0) and left.lateral_error == pytest.approx(3.0)
    right = r.project(np.array([40.0, -2.0]))
    assert right.lateral_error == pytest.approx(-2.0)
    past = r.project(np.array([130.0, 1.0]))
    assert past.s == pytest.approx(130.0)  # on the straight extension
    before = r.project(np.array([-20.0, 0.0]))
    assert before.s == pytest.approx(-20.0)
    np.testing.assert_allclose(r.point_at(150.0), [150.0, 0.0])
    np.testing.assert_allclose(r.point_at(-10.0), [-10.0, 0.0])


def test_projection_hint_keeps_to_the_current_pass_of_a_hairpin():
    # Out along y = 0, back along y = 8: at (50, 4.5) the return leg is nearer.
    pts = np.array([[0.0, 0.0], [100.0, 0.0], [100.0, 8.0], [0.0, 8.0]])
    r = Route(pts)
    assert r.project(np.array([50.0, 4.5])).s > 108.0
    hinted = r.project(np.array([50.0, 4.5]), s_hint=45.0, window=30.0)
    assert hinted.s == pytest.approx(50.0) and hinted.lateral_error == pytest.approx(4.5)


def test_route_heading_wraps_continuously():
    # Headings crossing +-pi: unwrapped internally, curvature stays small.
    a = np.linspace(math.pi - 0.5, math.pi + 0.5, 50)
    pts = np.column_stack([np.cos(a - math.pi / 2) * 200.0, np.sin(a - math.pi / 2) * 200.0])
    r = Route(pts, np.arctan2(np.sin(a), np.cos(a)))
    assert np.all(np.abs(r.curvature_at(np.linspace(0, r.length, 30))) < 0.01)


def test_bad_routes_are_refused():
    with pytest.raises(ValueError):
        Route(np.array([[0.0, np.nan], [1.0, 0.0]]))
    with pytest.raises(ValueError):
        Route(np.zeros((0, 2)))
    with pytest.raises(ValueError):
        Route(np.array([[0.0, 0.0]]))  # one point, no heading
    one = Route(np.array([[5.0, 5.0]]), np.array([0.5]))
    assert one.heading_at(0.0) == pytest.approx(0.5)


def test_commanded_yaw_rate_turns_the_short_way_and_clips():
    assert commanded_yaw_rate(0.0, 0.2, 1.0) == pytest.approx(0.2)
    assert commanded_yaw_rate(3.0, -3.0, 10.0) > 0.0  # across +-pi: left is shorter
    assert commanded_yaw_rate(0.0, 3.0, 0.5) == pytest.approx(0.5)
    assert commanded_yaw_rate(0.0, -3.0, 0.5) == pytest.approx(-0.5)
    assert commanded_yaw_rate(0.0, 0.0, 0.5, feedforward=2.0) == pytest.approx(0.5)


def test_desired_course_steers_back_to_the_route():
    r = Route(np.array([[0.0, 0.0], [100.0, 0.0]]))
    assert desired_course(r.project(np.array([10.0, 5.0])), 20.0) < 0.0   # left of it: turn right
    assert desired_course(r.project(np.array([10.0, -5.0])), 20.0) > 0.0
    cmd = follow_route(r, np.array([10.0, 0.0]), 0.3, 8.0, 0.5, 20.0)
    np.testing.assert_allclose(cmd.velocity_xy, 8.0 * np.array([math.cos(0.3), math.sin(0.3)]))
    assert cmd.yaw_rate == pytest.approx(-0.3)


def test_profile_catches_a_ridge_between_horizon_points():
    # A 1-cell-wide ridge; horizon nodes 30 m apart would step over it.
    grid = GridSpec(-100.0, -100.0, 10.0, 100, 20)
    z = np.zeros(grid.shape)
    z[:, 25] = 80.0  # cell centre x = 155
    terrain = Terrain(grid, z)
    route = Route(np.array([[0.0, 0.0], [800.0, 0.0]]))
    nodes = np.arange(0.0, 301.0, 30.0)
    assert terrain.height(nodes, 0 * nodes).max() < 80.0  # the nodes alone miss the peak
    prof = terrain_profile(route, 0.0, 300.0, terrain)
    assert prof.spacing <= 0.5 * grid.resolution
    assert prof.window_max(np.array([150.0]), np.array([180.0]))[0] == pytest.approx(80.0)
    assert prof.window_max(np.array([0.0]), np.array([100.0]))[0] == pytest.approx(0.0)


def test_profile_corridor_sees_terrain_beside_the_route():
    grid = GridSpec(-100.0, -100.0, 5.0, 100, 40)
    x, y = grid.meshgrid()
    terrain = Terrain(grid, np.where((y > 6.0) & (y < 9.0), 50.0, 0.0))
    route = Route(np.array([[0.0, 0.0], [300.0, 0.0]]))
    assert terrain_profile(route, 0.0, 100.0, terrain).height.max() < 50.0
    assert terrain_profile(route, 0.0, 100.0, terrain, corridor_half_width=10.0).height.max() > 40.0


def test_nan_cells_count_as_the_highest_terrain():
    grid = GridSpec(0.0, 0.0, 10.0, 10, 10)
    z = np.zeros(grid.shape)
    z[2, 2] = 30.0
    z[5, 5] = np.nan
    t = Terrain(grid, z)
    assert t.nan_cells == 1 and t.height(55.0, 55.0) == pytest.approx(30.0)
    with pytest.raises(ValueError):
        Terrain(grid, np.full(grid.shape, np.nan))


@settings(max_examples=40, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**31 - 1), slope=st.floats(0.2, 3.0), guess_frac=st.floats(0.0, 1.0))
def test_envelope_tangents_bound_the_terrain_everywhere(seed, slope, guess_frac):
    """Whatever the guess, a point meeting both tangent lines clears the (interpolated)
    terrain over a window of +-radius around it."""
    rng = np.random.default_rng(seed)
    grid = GridSpec(-50.0, -50.0, 10.0, 60, 10)
    x, _ = grid.meshgrid()
    z = rng.uniform(-20, 20) + np.cumsum(rng.normal(0, 8, grid.width))[None, :] + 0 * x
    terrain = Terrain(grid, z)
    route = Route(np.array([[0.0, 0.0], [600.0, 0.0]]))
    prof = terrain_profile(route, 0.0, 400.0, terrain, behind=10.0)
    radius = 5.0
    env = prof.envelope(radius, slope)
    s = np.linspace(0.0, 390.0, 400)
    guess = guess_frac * 390.0
    a, b, f = env.tangents(np.full(s.shape, guess))
    bound = np.maximum(np.maximum(a + slope * s, b - slope * s), f)
    dense = np.linspace(-5.0, 395.0, 4001)
    h = terrain.height(dense, 0 * dense)
    for si, bi in zip(s[::7], bound[::7]):
        near = np.abs(dense - si) <= radius
        assert bi >= h[near].max() - 1e-9
    # At the guess itself the bound is the envelope: no more than the Lipschitz envelope of
    # the samples (dilated by the radius and up to two spacings).
    ag, bg, fg = env.tangents(np.array([guess]))
    e = max(ag[0] + slope * guess, bg[0] - slope * guess, fg[0])
    exact = np.max(prof.height - slope * np.maximum(0.0, np.abs(guess - prof.s) - radius - 2 * prof.spacing))
    assert e <= exact + 1e-9


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-1e3, 1e3), min_size=1, max_size=120), st.integers(0, 40))
def test_running_max_is_scipys_maximum_filter1d_with_nearest_ends(values, half):
    from scipy.ndimage import maximum_filter1d  # the reference the controller no longer imports

    x = np.array(values)
    np.testing.assert_array_equal(running_max(x, 2 * half + 1), maximum_filter1d(x, size=2 * half + 1, mode="nearest"))


def test_running_max_refuses_an_even_or_empty_window():
    for width in (0, 2, -1):
        with pytest.raises(ValueError, match="odd window"):
            running_max(np.zeros(5), width)
