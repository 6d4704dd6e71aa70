"""The planner's per-point fast paths give exactly what the vectorised code gives."""
from __future__ import annotations

import numpy as np
import shapely
from shapely.geometry import Polygon

from hedac_planner.hedac import HedacSolver
from sar_common.grid import GridSpec


def _solver_and_u() -> tuple[HedacSolver, np.ndarray]:
    grid = GridSpec(-1000.0, -1000.0, 10.0, 120, 100)
    x, y = grid.meshgrid()
    area = Polygon([(-950, -950), (150, -900), (120, -60), (-900, -80), (-950, -500)])
    area = area.difference(Polygon([(-400, -400), (-300, -400), (-300, -300)]))  # a hole: ghost cells inside
    mask = shapely.contains_xy(area, x, y)
    m = np.where(mask, np.random.default_rng(1).random(grid.shape), np.nan)
    solver = HedacSolver(grid, 10.0, 1e-3, mask)
    return solver, solver.solve(m)


def test_gradient_field_equals_the_cellwise_differences() -> None:
    solver, u = _solver_and_u()
    gx, gy = solver.gradient(u)
    rows, cols = np.nonzero(solver.mask)
    cell_gx, cell_gy = solver._gradient_cells(u, rows, cols)
    assert np.array_equal(gx[rows, cols], cell_gx) and np.array_equal(gy[rows, cols], cell_gy)
    assert np.isnan(gx[~solver.mask]).all() and np.isnan(gy[~solver.mask]).all()


def test_point_gradient_and_inside_equal_the_vectorised_ones() -> None:
    solver, u = _solver_and_u()
    rng = np.random.default_rng(2)
    # on the grid, off it (clamped), on cell edges and centres
    px = np.concatenate([rng.uniform(-1100, 300, 2000), -1000 + 10 * np.arange(40), [-1000.0, 200.0]])
    py = np.concatenate([rng.uniform(-1100, 100, 2000), -995 + 10 * np.arange(40), [-1000.0, 0.0]])
    fn = solver.gradient_function(u)
    vx, vy = solver.gradient_at(u, px, py)
    point = np.array([fn(float(a), float(b)) for a, b in zip(px, py)])
    assert np.array_equal(vx, point[:, 0], equal_nan=True) and np.array_equal(vy, point[:, 1], equal_nan=True)
    assert np.isfinite(point).any() and np.isnan(point).any()  # both cases exercised
    inside = solver.inside(px, py)
    assert np.array_equal(inside, [solver.inside(float(a), float(b)) for a, b in zip(px, py)])
    assert inside.any() and not inside.all()


def test_potential_point_inside_equals_the_vectorised_one_near_every_edge() -> None:
    """HedacPotential.inside on one point (interior cells answer without shapely) gives what
    the vectorised test gives, also on points scattered along the area's outer and hole edges."""
    from hedac_planner.potential import HedacPotential

    grid = GridSpec(-1000.0, -1000.0, 10.0, 120, 100)
    area = Polygon([(-950, -950), (150, -900), (120, -60), (-900, -80), (-950, -500)])
    area = area.difference(Polygon([(-400, -400), (-300, -400), (-300, -300)]))
    potential = HedacPotential(10.0, 1e-3, grid.resolution)
    potential.set_area(area)
    x, y = grid.meshgrid()
    m = np.where(shapely.contains_xy(area, x, y), 1.0, np.nan)
    potential.update(grid, m)
    rng = np.random.default_rng(3)
    edge = shapely.line_interpolate_point(area.boundary, rng.uniform(0, area.boundary.length, 3000))
    ex, ey = shapely.get_x(edge) + rng.normal(0, 3, 3000), shapely.get_y(edge) + rng.normal(0, 3, 3000)
    px = np.concatenate([rng.uniform(-1100, 300, 3000), ex])
    py = np.concatenate([rng.uniform(-1100, 100, 3000), ey])
    vectorised = potential.inside(px, py)
    point = np.array([potential.inside(float(a), float(b)) for a, b in zip(px, py)])
    assert np.array_equal(vectorised, point)
    assert potential._interior_cells().sum() > 0.8 * potential.solver.mask.sum()  # the fast path serves most cells
    assert vectorised.any() and not vectorised.all()


def test_wrap_angle_of_a_float_equals_the_array_arithmetic() -> None:
    import math

    from sar_common.geodesy import wrap_angle

    rng = np.random.default_rng(3)
    angles = np.concatenate([rng.uniform(-50.0, 50.0, 20000), [math.pi, -math.pi, 0.0, -0.0, 3 * math.pi,
                                                               -3 * math.pi, 2 * math.pi, 1e-300, -1e-300, 1e10]])
    fast = [wrap_angle(float(a)) for a in angles]
    assert all(type(w) is float for w in fast)
    reference = wrap_angle(angles)  # the array path
    assert np.array_equal(np.array(fast), reference)
    assert [math.copysign(1.0, w) for w in fast] == np.copysign(1.0, reference).tolist()


def test_route_message_is_the_one_built_from_rclpy_objects() -> None:
    """planner_base.route_to_path serializes the route itself: the same Path as building it
    pose by pose from rclpy's message classes (the planner's former way)."""
    import math

    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Path
    from rclpy.serialization import deserialize_message

    from hedac_planner.planner_base import route_to_path
    from sar_common.ros.conversions import seconds_to_time

    rng = np.random.default_rng(4)
    for count, t in ((0, 0.0), (1, 12.3), (121, 1499.9), (121, 3.0000000004)):
        route = np.column_stack([rng.uniform(-1e4, 1e4, count), rng.uniform(-1e4, 1e4, count),
                                 rng.uniform(-4.0, 4.0, count)])
        expected = Path()
        expected.header.frame_id = "map"
        expected.header.stamp = seconds_to_time(t)
        for k, (x, y, heading) in enumerate(route):
            pose = PoseStamped()
            pose.header.frame_id = "map"
            pose.header.stamp = seconds_to_time(t + k * 0.25)
            pose.pose.position.x, pose.pose.position.y = float(x), float(y)
            pose.pose.orientation.z, pose.pose.orientation.w = math.sin(0.5 * heading), math.cos(0.5 * heading)
            expected.poses.append(pose)
        assert deserialize_message(route_to_path(route, t, 0.25), Path) == expected
