"""The MPC on its own: plans, constraints along the whole predicted route, fallback."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sar_common.presets import uav_limits

from mpc_controller.mpc import MpcConfig, MpcPlan, MpcState, TerrainMpc
from mpc_controller.route_tracking import Route, Terrain, terrain_profile

import controller_testlib as lib

M210 = uav_limits("matrice_210_v2")
MAVIC = uav_limits("mavic_2_enterprise_dual")
STRAIGHT = lib.straight_route(3000.0, start=(-500.0, 0.0))
GRID = lib.grid_for(1200.0, 10.0)
_MPCS: dict = {}


def mpc_for(limits, **kw) -> TerrainMpc:
    key = (limits.name, tuple(sorted(kw.items())))
    if key not in _MPCS:
        _MPCS[key] = TerrainMpc(limits, MpcConfig(**kw))
    return _MPCS[key]


def profile(mpc: TerrainMpc, terrain: Terrain, route: Route = STRAIGHT, s0: float = 500.0):
    behind, ahead = mpc.profile_extent()
    return terrain_profile(route, s0, ahead, terrain, behind=behind)


def dense_track(plan: MpcPlan, dt: float = 0.01) -> tuple[np.ndarray, np.ndarray]:
    """Distance and height along the plan, integrated finely from the node velocities."""
    t = np.arange(0.0, plan.duration + 1e-9, dt)
    v = np.interp(t, plan.t, plan.v_h)
    w = np.interp(t, plan.t, plan.v_z)
    s = np.concatenate([[0.0], np.cumsum(0.5 * dt * (v[1:] + v[:-1]))])
    z = plan.z[0] + np.concatenate([[0.0], np.cumsum(0.5 * dt * (w[1:] + w[:-1]))])
    return s, z


def assert_within_limits(plan: MpcPlan, limits) -> None:
    tol = 1e-6
    assert np.all(plan.v_h >= limits.horizontal_speed_min - tol)
    assert np.all(plan.v_h <= limits.horizontal_speed_max + tol)
    assert np.all(plan.v_z >= limits.vertical_speed_min - tol)
    assert np.all(plan.v_z <= limits.vertical_speed_max + tol)
    dt = np.diff(plan.t)
    a_h, a_v = np.diff(plan.v_h) / dt, np.diff(plan.v_z) / dt
    assert np.all(a_h >= limits.horizontal_accel_min - tol) and np.all(a_h <= limits.horizontal_accel_max + tol)
    assert np.all(a_v >= limits.vertical_accel_min - tol) and np.all(a_v <= limits.vertical_accel_max + tol)
    assert np.all(np.abs(plan.phi) <= limits.incline_max + tol)


def test_flat_terrain_full_speed_at_goal_height():
    mpc = mpc_for(M210)
    plan = mpc.solve(MpcState(z=55.0, v_h=10.0, v_z=0.0), profile(mpc, lib.flat(GRID)))
    assert plan.success and plan.status == "optimal"
    np.testing.assert_allclose(plan.v_h, 10.0, atol=1e-3)
    np.testing.assert_allclose(plan.z, 55.0, atol=1e-2)
    np.testing.assert_allclose(plan.rho, 10.0, atol=1e-3)
    assert plan.solve_time > 0 and plan.iterations >= 1
    # From rest it accelerates within the limits to full speed.
    plan = mpc.solve(MpcState(z=55.0, v_h=0.0, v_z=0.0), profile(mpc, lib.flat(GRID)))
    assert plan.success and plan.v_h[-1] > 9.5
    assert_within_limits(plan, M210)
    # From low it climbs back toward the goal height.
    plan = mpc.solve(MpcState(z=40.0, v_h=5.0, v_z=0.0), profile(mpc, lib.flat(GRID)))
    assert plan.success and plan.z[-1] > 50.0 and plan.v_h[-1] > 5.0
    assert_within_limits(plan, M210)


def test_cliff_is_climbed_before_it_is_reached():
    mpc = mpc_for(M210)
    prof = profile(mpc, lib.cliff(GRID, 100.0, 40.0))  # 100 m ahead
    plan = mpc.solve(MpcState(z=55.0, v_h=10.0, v_z=0.0), prof)
    assert plan.success
    s, z = dense_track(plan)
    ground = prof.height_at(s)
    assert np.min(z - ground) >= 35.0 - 1e-6
    assert plan.min_clearance >= 35.0 - 1e-6
    assert plan.z[-1] > 40.0 + 35.0
    assert_within_limits(plan, M210)


def test_steep_ridge_makes_it_slow_down_rather_than_fail():
    mpc = mpc_for(M210)
    prof = profile(mpc, lib.ridge(GRID, 100.0, 80.0, 15.0))
    plan = mpc.solve(MpcState(z=55.0, v_h=10.0, v_z=0.0), prof)
    assert plan.success
    assert plan.v_h.min() < 7.0  # traded speed for height
    s, z = dense_track(plan)
    assert np.min(z - prof.height_at(s)) >= 35.0 - 1e-6


def test_infeasible_wall_gives_the_brake_and_climb_fallback():
    mpc = mpc_for(M210)
    prof = profile(mpc, lib.cliff(GRID, 60.0, 300.0))  # 60 m ahead, far above any climb
    plan = mpc.solve(MpcState(z=55.0, v_h=10.0, v_z=0.0), prof)
    assert not plan.success
    assert plan.status == "infeasible"
    assert plan.v_h[-1] == 0.0 and plan.v_z[-1] == M210.vertical_speed_max
    assert np.all(np.diff(plan.v_h) <= 0.0) and np.all(np.diff(plan.v_z) >= 0.0)
    assert_within_limits(plan, M210)
    assert plan.s[-1] < 60.0  # it stops before the wall
    assert mpc.failures >= 1


def test_over_budget_solve_falls_back():
    mpc = mpc_for(M210, solve_time_budget=1e-6)
    plan = mpc.solve(MpcState(z=55.0, v_h=8.0, v_z=0.0), profile(mpc, lib.flat(GRID)))
    assert plan.status == "over_budget" and not plan.success
    assert plan.v_h[-1] == 0.0


def test_the_budget_counts_cpu_time_not_the_time_the_os_gave_others(monkeypatch):
    """A solve descheduled for seconds (a busy machine: wall time jumps, CPU time does not)
    plans exactly what it plans on an idle one: the budget never cuts its terrain iterations."""
    import mpc_controller.mpc as mpc_module

    state, terrain = MpcState(z=55.0, v_h=8.0, v_z=0.0), lib.ridge(GRID, 100.0, 50.0, 30.0)
    idle = mpc_for(M210, solve_time_budget=0.5)
    expected = idle.solve(state, profile(idle, terrain))
    real = mpc_module.time.perf_counter
    jumps = iter(range(10**6))
    monkeypatch.setattr(mpc_module.time, "perf_counter", lambda: real() + 10.0 * next(jumps))
    busy = mpc_for(M210, solve_time_budget=0.5)
    plan = busy.solve(state, profile(busy, terrain))
    assert plan.success and plan.status == expected.status and plan.iterations == expected.iterations
    np.testing.assert_array_equal(plan.v_h, expected.v_h)
    np.testing.assert_array_equal(plan.v_z, expected.v_z)
    assert plan.solve_time >= 10.0  # the wall time it took is still what is reported


def test_ceiling_is_respected_and_too_low_a_ceiling_is_infeasible():
    mpc = mpc_for(M210)
    prof = profile(mpc, lib.ridge(GRID, 100.0, 50.0, 30.0))
    state = MpcState(z=55.0, v_h=10.0, v_z=0.0)
    assert mpc.solve(state, prof, ceiling=200.0).s[-1] > 100.0  # flies over the ridge
    # A ceiling under ridge + h_min: it stays before the ridge, under the ceiling.
    plan = mpc.solve(state, prof, ceiling=70.0)
    assert plan.success and np.all(plan.z_sub <= 70.0 + 1e-6)
    s, z = dense_track(plan)
    assert np.min(z - prof.height_at(s)) >= 35.0 - 1e-6
    assert plan.s[-1] < 100.0
    # A ceiling under h_min above flat ground cannot be met at all.
    plan = mpc.solve(MpcState(z=30.0, v_h=5.0, v_z=0.0), profile(mpc, lib.flat(GRID)), ceiling=30.0)
    assert not plan.success and plan.status == "infeasible"


def test_tight_curve_caps_the_speed_at_the_yaw_rate_limit():
    route = lib.arc_route(10.0, math.pi, lead=200.0)
    mpc = mpc_for(MAVIC)
    prof = profile(mpc, lib.flat(GRID), route, s0=120.0)  # the arc starts 80 m ahead
    plan = mpc.solve(MpcState(z=55.0, v_h=8.0, v_z=0.0), prof)
    assert plan.success
    kappa = prof.curvature_max(plan.s_sub, plan.s_sub)
    v_sub = np.interp(plan.t_sub, plan.t, plan.v_h)
    in_arc = kappa > 0.05
    assert np.any(in_arc)
    assert np.all(v_sub[in_arc] * kappa[in_arc] <= MAVIC.yaw_rate_max + 1e-6)


@pytest.mark.parametrize("formulation,solver", [("qp", "qpoases"), ("qp", "osqp"), ("qp", "ipopt"), ("nlp", "ipopt")])
def test_solvers_agree_with_the_default(formulation, solver):
    ref = mpc_for(M210)
    other = mpc_for(M210, formulation=formulation, solver=solver, solve_time_budget=5.0)
    prof = profile(ref, lib.cliff(GRID, 120.0, 40.0))
    state = MpcState(z=60.0, v_h=9.0, v_z=0.5)
    a, b = ref.solve(state, prof), other.solve(state, prof)
    assert a.success and b.success
    np.testing.assert_allclose(b.v_h, a.v_h, atol=0.05)
    np.testing.assert_allclose(b.z, a.z, atol=0.1)


@settings(max_examples=40, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**31 - 1), preset=st.sampled_from(["matrice_210_v2", "mavic_2_enterprise_dual"]),
       height=st.floats(36.0, 120.0), speed=st.floats(0.0, 1.0), climb=st.floats(-1.0, 1.0))
def test_every_plan_clears_the_terrain_along_the_whole_route(seed, preset, height, speed, climb):
    """Random terrains and start states: a successful plan stays >= h_min above the terrain at
    every instant (dense check between and inside the MPC steps), and within the limits; a
    failed one is the brake-and-climb fallback."""
    limits = uav_limits(preset)
    rng = np.random.default_rng(seed)
    terrain = lib.random_terrain(GRID, rng)
    mpc = mpc_for(limits)
    prof = profile(mpc, terrain)
    z0 = float(prof.height_at(0.0)) + height
    v0 = speed * limits.horizontal_speed_max
    w0 = climb * (limits.vertical_speed_max if climb > 0 else -limits.vertical_speed_min)
    plan = mpc.solve(MpcState(z0, v0, w0), prof)
    assert_within_limits(plan, limits)
    if plan.success:
        s, z = dense_track(plan)
        xy = STRAIGHT.point_at(500.0 + s)
        clearance = z - terrain.height(xy[:, 0], xy[:, 1])
        assert clearance[1:].min() >= 35.0 - 1e-3
    else:
        assert plan.v_h[-1] <= plan.v_h[0] and plan.v_z[-1] >= min(plan.v_z[0], limits.vertical_speed_max)


def test_bad_inputs_are_refused():
    with pytest.raises(ValueError):
        MpcConfig(horizon_steps=0)
    with pytest.raises(ValueError):
        MpcConfig(goal_height=20.0, min_height=35.0)
    with pytest.raises(ValueError):
        MpcConfig(formulation="nlp", solver="daqp")
    with pytest.raises(ValueError):
        MpcConfig(weight_speed=float("nan"))
    mpc = mpc_for(M210)
    with pytest.raises(ValueError, match="finite"):
        mpc.solve(MpcState(float("nan"), 0.0, 0.0), profile(mpc, lib.flat(GRID)))
    short = terrain_profile(STRAIGHT, 500.0, 50.0, lib.flat(GRID), behind=10.0)
    with pytest.raises(ValueError, match="does not cover"):
        mpc.solve(MpcState(55.0, 0.0, 0.0), short)


def test_plan_interpolation_and_derived_controls():
    mpc = mpc_for(M210)
    plan = mpc.solve(MpcState(z=40.0, v_h=2.0, v_z=0.0), profile(mpc, lib.flat(GRID)))
    v, w = plan.velocity_at(1.5)
    assert v == pytest.approx(np.interp(1.5, plan.t, plan.v_h))
    assert plan.velocity_at(1e3) == (pytest.approx(plan.v_h[-1]), pytest.approx(plan.v_z[-1]))
    np.testing.assert_allclose(plan.rho * np.cos(plan.phi), plan.v_h, atol=1e-9)
    np.testing.assert_allclose(plan.rho * np.sin(plan.phi), plan.v_z, atol=1e-9)
    assert replace(plan, status="fallback").success is False
