"""The turning law and the predicted route: rate limit, convergence, staying in the domain."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hedac_planner.hedac import HedacSolver
from hedac_planner.route import inward_direction, predict_route, turn_toward
from sar_common.geodesy import wrap_angle
from sar_common.grid import GridSpec
from sar_common.presets import uav_limits

angles = st.floats(min_value=-10.0, max_value=10.0, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(angles, angles, st.floats(min_value=0.01, max_value=3.0), st.floats(min_value=0.01, max_value=2.0))
def test_turn_never_exceeds_rate_and_goes_the_short_way(heading, desired, rate, dt):
    new = turn_toward(heading, desired, rate, dt)
    turned = float(wrap_angle(new - heading))
    assert abs(turned) <= rate * dt + 1e-9
    error = float(wrap_angle(desired - heading))
    if abs(error) > 1e-9 and abs(abs(error) - math.pi) > 1e-6:
        assert math.copysign(1.0, turned) == math.copysign(1.0, error)  # shortest direction
    # Never overshoots: the remaining error only shrinks.
    assert abs(float(wrap_angle(desired - new))) <= abs(error) + 1e-9
    assert -math.pi <= new < math.pi


def test_turn_reaches_target_in_expected_steps():
    rate, dt = math.radians(30), 0.1
    heading, target = math.radians(170), math.radians(-100)  # 90 deg through +-180
    steps = 0
    while abs(float(wrap_angle(target - heading))) > 1e-12:
        heading = turn_toward(heading, target, rate, dt)
        steps += 1
        assert steps < 1000
    assert steps == math.ceil(math.radians(90) / (rate * dt) - 1e-9)
    assert heading == pytest.approx(target)


def test_turn_rejects_negative_rate():
    with pytest.raises(ValueError):
        turn_toward(0.0, 1.0, -1.0, 0.1)


def rect_with_hole(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    x, y = np.asarray(x), np.asarray(y)
    inside = (x > 0) & (x < 600) & (y > 0) & (y < 400)
    return inside & ((x - 300) ** 2 + (y - 200) ** 2 > 80**2)


def max_turn(route: np.ndarray) -> float:
    return float(np.max(np.abs(wrap_angle(np.diff(route[:, 2])))))


@pytest.mark.parametrize("preset", ["matrice_210_v2", "mavic_2_enterprise_dual"])
@pytest.mark.parametrize("field", [(1.0, 0.0), (0.0, -1.0), (-1.0, 0.3), "into_hole", "outward"])
def test_route_stays_inside_and_respects_turn_rate(preset, field):
    limits = uav_limits(preset)
    if field == "into_hole":
        gradient = lambda x, y: (300.0 - x, 200.0 - y)
    elif field == "outward":  # adversarial: always away from the centre
        gradient = lambda x, y: (x - 300.0, y - 200.0)
    else:
        gradient = lambda x, y, g=field: g
    dt = 0.5
    route = predict_route(
        gradient, 100.0, 120.0, 0.3, limits.horizontal_speed_max, limits.yaw_rate_max, dt, 600, rect_with_hole
    )
    assert route.shape == (601, 3)
    assert rect_with_hole(route[:, 0], route[:, 1]).all()
    assert max_turn(route) <= limits.yaw_rate_max * dt + 1e-9
    steps = np.hypot(*np.diff(route[:, :2], axis=0).T)
    assert np.all(steps <= limits.horizontal_speed_max * dt + 1e-9)
    # The UAV keeps flying (turning on the spot is only a last resort).
    assert np.mean(steps > 0.99 * limits.horizontal_speed_max * dt) > 0.9


def test_route_follows_gradient_and_converges():
    limits = uav_limits("matrice_210_v2")
    target = np.array([400.0, 300.0])
    route = predict_route(
        lambda x, y: (target[0] - x, target[1] - y), 50.0, 50.0, math.pi, limits.horizontal_speed_max,
        limits.yaw_rate_max, 0.5, 100, None,
    )
    # It turns around (rate-limited) and then heads straight for the target.
    distances = np.hypot(*(route[:, :2] - target).T)
    assert distances.min() < limits.horizontal_speed_max * 0.5 * 2
    assert max_turn(route) <= limits.yaw_rate_max * 0.5 + 1e-9
    k = 10
    heading_to_target = np.arctan2(target[1] - route[k, 1], target[0] - route[k, 0])
    assert abs(float(wrap_angle(route[k, 2] - heading_to_target))) < 1e-6


def test_vanishing_gradient_keeps_heading():
    route = predict_route(lambda x, y: (0.0, 0.0), 0.0, 0.0, 1.0, 5.0, 1.0, 0.5, 10)
    assert np.allclose(route[:, 2], 1.0)
    assert np.allclose(route[-1, :2], [25.0 * math.cos(1.0), 25.0 * math.sin(1.0)])
    route = predict_route(lambda x, y: (math.nan, math.nan), 0.0, 0.0, -2.0, 5.0, 1.0, 0.5, 4)
    assert np.allclose(route[:, 2], -2.0)
    route = predict_route(lambda x, y: (1e-20, 0.0), 0.0, 0.0, 2.0, 5.0, 1.0, 0.5, 4, min_gradient=1e-15)
    assert np.allclose(route[:, 2], 2.0)


def test_start_outside_heads_into_domain():
    limits = uav_limits("mavic_2_enterprise_dual")
    route = predict_route(
        lambda x, y: (0.0, 1.0), -150.0, 200.0, math.pi, limits.horizontal_speed_max, limits.yaw_rate_max, 0.5, 200,
        rect_with_hole,
    )
    inside = rect_with_hole(route[:, 0], route[:, 1])
    first = int(np.argmax(inside))
    assert first > 0 and inside[first:].all()


def test_inward_direction_points_to_interior():
    heading = inward_direction(rect_with_hole, 595.0, 200.0, (20.0,))
    assert abs(float(wrap_angle(heading - math.pi))) < math.radians(30)
    assert inward_direction(rect_with_hole, 5000.0, 5000.0, (10.0,)) is None


def test_route_on_hedac_potential_stays_in_grid_domain():
    """The node's set-up: gradient and domain from a solver on an irregular mask."""
    grid = GridSpec(0.0, 0.0, 10.0, 60, 40)
    x, y = grid.meshgrid()
    mask = rect_with_hole(x, y) & ((x - 450) ** 2 + (y - 300) ** 2 > 50**2)
    solver = HedacSolver(grid, 100.0**2, 1.0, mask)
    m = np.exp(-((x - 520) ** 2 + (y - 60) ** 2) / (2 * 60.0**2))
    u = solver.solve(m)
    limits = uav_limits("matrice_210_v2")
    route = predict_route(
        solver.gradient_function(u), 80.0, 350.0, 0.0, limits.horizontal_speed_max, limits.yaw_rate_max, 0.5, 120,
        solver.inside,
    )
    assert solver.inside(route[:, 0], route[:, 1]).all()
    assert np.hypot(route[-1, 0] - 520, route[-1, 1] - 60) < 80.0  # it reached the blob


def test_route_rejects_bad_input():
    with pytest.raises(ValueError, match="non-finite"):
        predict_route(lambda x, y: (1.0, 0.0), math.nan, 0.0, 0.0, 5.0, 1.0, 0.5, 4)
    with pytest.raises(ValueError, match="yaw_rate_max > 0"):
        predict_route(lambda x, y: (1.0, 0.0), 0.0, 0.0, 0.0, 5.0, 0.0, 0.5, 4)
