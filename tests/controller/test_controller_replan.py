"""When the MPC re-solves: every replan_period, and at once when the route leaves the old
one or the vehicle leaves the plan's tube (pure controller, no ROS)."""
from __future__ import annotations

import numpy as np

from mpc_controller.controller import MpcTrackingController, TrackingSettings, VehicleState
from mpc_controller.route_tracking import Route, route_deviation
from sar_common.presets import uav_limits
from sar_common.safety import SafetyLimits

from controller_testlib import flat, grid_for

UAV = uav_limits("matrice_210_v2")


def straight(y: float = 0.0, heading: float = 0.0, length: float = 600.0) -> Route:
    s = np.linspace(0.0, length, 61)
    pts = np.column_stack([s * np.cos(heading), y + s * np.sin(heading)])
    return Route(pts, np.full(len(s), heading))


def controller(period: float = 1.0) -> MpcTrackingController:
    c = MpcTrackingController(UAV, settings=TrackingSettings(replan_period=period))
    grid = grid_for()
    c.set_terrain(flat(grid))
    c.set_safety(SafetyLimits(35.0, 500.0))
    c.set_route(straight())
    return c


def cruise(c: MpcTrackingController, t: float, z: float, speed: float) -> None:
    c.step(VehicleState(t, np.array([speed * t, 0.0, z]), np.array([speed, 0.0, 0.0]), 0.0), 0.1)


def test_route_deviation_measures_the_distance_from_the_old_route() -> None:
    old = straight()
    assert route_deviation(old, straight(), 200.0) == 0.0
    assert abs(route_deviation(old, straight(y=4.0), 200.0) - 4.0) < 1e-9
    bent = straight(heading=0.1)  # leaves the old route by ~ s * sin(0.1)
    assert 15.0 < route_deviation(old, bent, 200.0) < 21.0
    assert route_deviation(old, bent, 20.0) < 2.1


def test_the_plan_is_flown_between_periods_and_a_same_route_keeps_it() -> None:
    c = controller(period=1.0)
    z = 55.0
    plan_z = None
    for k in range(10):  # t = 0 .. 0.9: one solve
        t = 0.1 * k
        if plan_z is not None:
            z = plan_z(t)
        cruise(c, t, z, 0.0 if k == 0 else min(2.0 * t, 10.0))
        plan = c.plan
        plan_z = lambda t, p=plan, t0=0.0: float(np.interp(t - t0, p.t, p.z))  # noqa: E731 - fly the plan
    assert c.stats.solves == 1 and dict(c.stats.replans) == {"first": 1}
    c.set_route(straight(y=1.0))  # the planner's next epoch: the same path, 1 m off
    cruise(c, 0.95, plan_z(0.95), 1.9)
    assert c.stats.solves == 1  # kept: within route_change_tolerance, before the period
    cruise(c, 1.0, plan_z(1.0), 2.0)
    assert c.stats.solves == 2 and c.stats.replans["period"] == 1


def test_a_new_route_or_leaving_the_tube_resolves_at_once() -> None:
    c = controller(period=5.0)
    cruise(c, 0.0, 55.0, 0.0)
    assert c.stats.solves == 1
    c.set_route(straight(heading=0.5))  # a real turn: leaves the old route by far more than 5 m
    cruise(c, 0.1, 55.0, 0.2)
    assert c.stats.solves == 2 and c.stats.replans["inputs"] == 1
    planned = float(np.interp(0.1, c.plan.t, c.plan.z))
    cruise(c, 0.3, planned + 10.0, 0.6)  # pushed 10 m above the plan (a gust, a bad estimate)
    assert c.stats.solves == 3 and c.stats.replans["tube"] == 1
    summary = c.stats.solve_time_summary()
    assert summary["solve_time_mean_ms"] > 0 and summary["solve_cpu_mean_ms"] > 0
