#!/usr/bin/env python3
"""MPC solve time per control step, QP solvers vs IPOPT, on the same problems.

1. Closed loop flights (MPC + guard + sim_uav.kinematics, 10 Hz, re-solve every step)
   over random synthetic terrains (ridges, cliffs, dolines, hills) for both presets of
   Table 2 record every MPC problem (state, terrain profile, warm start).
2. Each recorded problem (every ``--stride``-th) is solved again by every solver
   configuration with the same inputs (the same warm start), timing each solve
   (all convex-concave iterations included) and comparing the plans with the default's.
3. Re-solving every sim step vs every 1 s: the same flights flown both ways.

Prints median / p95 / max solve time against the 3 s MPC step (and the 0.1 s sim step)
and the target p95 <= 20 ms. Run: ``python bench/bench_mpc.py [--quick]``.
"""
from __future__ import annotations

import argparse
import sys
import time
from collections import Counter
from dataclasses import replace

import numpy as np

from sar_common.grid import GridSpec
from sar_common.presets import uav_limits
from sim_uav import kinematics as kin

from mpc_controller.controller import MpcTrackingController, TrackingSettings, VehicleState
from mpc_controller.mpc import MpcConfig, TerrainMpc
from mpc_controller.route_tracking import Route, Terrain

PRESETS = ("matrice_210_v2", "mavic_2_enterprise_dual")
CONFIGS = (("qp", "daqp"), ("qp", "qpoases"), ("qp", "osqp"), ("qp", "ipopt"), ("nlp", "ipopt"))
DT, TAU = 0.1, 0.7


def random_terrain(rng: np.random.Generator) -> Terrain:
    grid = GridSpec(-300.0, -600.0, 10.0, 140, 120)
    x, y = grid.meshgrid()
    z = 15.0 * np.sin(x / rng.uniform(80, 300)) * np.cos(y / rng.uniform(80, 300))
    for _ in range(5):
        cx, kind = rng.uniform(80, 800), rng.integers(0, 3)
        if kind == 0:
            z = z + rng.uniform(20, 120) * np.exp(-(((x - cx) / rng.uniform(10, 60)) ** 2))
        elif kind == 1:
            z = z + np.where(x >= cx, rng.uniform(-40, 70), 0.0)
        else:
            r = np.hypot(x - cx, y - rng.uniform(-50, 50))
            z = z - rng.uniform(20, 80) * np.clip(1.5 - 1.5 * (r / rng.uniform(30, 120)) ** 2, 0.0, 1.0)
    return Terrain(grid, z)


def route_for(rng: np.random.Generator) -> Route:
    """Straight along +x with a gentle random meander."""
    s = np.arange(0.0, 1400.0, 5.0)
    y = rng.uniform(10, 40) * np.sin(s / rng.uniform(150, 400))
    pts = np.column_stack([s - 100.0, y])
    d = np.gradient(pts, axis=0)
    return Route(pts, np.arctan2(d[:, 1], d[:, 0]))


def fly(controller: MpcTrackingController, terrain: Terrain, route: Route, duration: float,
        record: list | None = None) -> dict:
    controller.set_terrain(terrain)
    controller.set_route(route)
    lim = controller.uav
    if record is not None:
        solve = controller.mpc.solve

        def recording(state, profile, **kw):
            plan = solve(state, profile, **kw)
            record.append((state, profile, kw))
            return plan
        controller.mpc.solve = recording
    st = kin.VehicleState(x=-100.0, y=0.0, z=float(terrain.height(-100.0, 0.0)) + 55.0,
                          vx=0.5 * lim.horizontal_speed_max)
    heights, speeds, wall = [], [], 0.0
    for k in range(int(round(duration / DT))):
        state = VehicleState(k * DT, np.array([st.x, st.y, st.z]), np.array([st.vx, st.vy, st.vz]), st.yaw)
        t0 = time.perf_counter()
        cmd = controller.step(state, DT)
        wall += time.perf_counter() - t0
        st = kin.step(st, kin.Setpoint(*cmd.velocity, cmd.yaw_rate), lim, DT, TAU)
        heights.append(st.z - float(terrain.height(st.x, st.y)))
        speeds.append(st.horizontal_speed)
    guard = controller.guard
    return {"min_height": min(heights), "mean_speed": float(np.mean(speeds)),
            "guard": guard.total_interventions if guard else 0, "fallbacks": controller.stats.fallbacks,
            "solves": controller.stats.solves, "controller_wall": wall}


def stats_ms(times: list[float]) -> str:
    a = 1e3 * np.asarray(times)
    return f"median {np.median(a):7.2f}  p95 {np.percentile(a, 95):7.2f}  max {a.max():7.2f} ms"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--flights", type=int, default=3, help="flights per preset")
    ap.add_argument("--duration", type=float, default=60.0, help="flight duration [s sim time]")
    ap.add_argument("--stride", type=int, default=5, help="replay every n-th recorded problem")
    ap.add_argument("--quick", action="store_true", help="1 flight of 30 s per preset")
    ap.add_argument("--seed", type=int, default=7)
    args = ap.parse_args()
    if args.quick:
        args.flights, args.duration = 1, 30.0
    print(f"MPC benchmark: {args.flights} flights x {args.duration:g} s per preset, replay stride {args.stride}")
    default = MpcConfig()
    print(f"default: {default.formulation}/{default.solver}, N={default.horizon_steps} x T={default.step_duration:g} s, "
          f"{default.substeps} sub-points per step; control step {default.step_duration:g} s, sim step {DT:g} s")
    target_p95 = 0.020
    overall_ok = True
    for preset in PRESETS:
        lim = uav_limits(preset)
        rng = np.random.default_rng(args.seed)
        problems = []
        flights = []
        for _ in range(args.flights):
            terrain, route = random_terrain(rng), route_for(rng)
            flights.append((terrain, route))
            res = fly(MpcTrackingController(lim), terrain, route, args.duration, problems)
            print(f"[{preset}] reference flight: min height {res['min_height']:.1f} m, mean speed "
                  f"{res['mean_speed']:.2f} m/s, {res['fallbacks']} fallbacks, {res['guard']} guard interventions")
        replay = problems[::args.stride]
        print(f"[{preset}] {len(problems)} problems recorded, {len(replay)} replayed per solver")
        ref_plans = None
        for formulation, solver in CONFIGS:
            mpc = TerrainMpc(lim, replace(default, formulation=formulation, solver=solver, solve_time_budget=10.0))
            times, cpu, plans, statuses = [], [], [], Counter()
            for state, profile, kw in replay:
                c0 = time.thread_time()
                plan = mpc.solve(state, profile, **kw)
                cpu.append(time.thread_time() - c0)
                times.append(plan.solve_time)
                plans.append(plan)
                statuses[plan.status] += 1
            if ref_plans is None:
                ref_plans = plans
            both = [(a, b) for a, b in zip(ref_plans, plans) if a.success and b.success]
            dv = max((abs(a.v_h[1] - b.v_h[1]) for a, b in both), default=0.0)
            dz = max((abs(a.z[1] - b.z[1]) for a, b in both), default=0.0)
            p95 = float(np.percentile(times, 95))
            ratio = p95 / default.step_duration
            flag = "ok" if p95 <= target_p95 else "over target"
            if (formulation, solver) == (default.formulation, default.solver) and p95 > target_p95:
                overall_ok = False
            print(f"[{preset}] {formulation:>3}/{solver:<8} wall {stats_ms(times)}  p95/T = {ratio:.1e} ({flag})")
            print(f"[{preset}]              cpu  {stats_ms(cpu)}; {dict(statuses)}; vs "
                  f"{CONFIGS[0][0]}/{CONFIGS[0][1]}: max |dv_h| {dv:.2f} m/s, max |dz| {dz:.2f} m")
        # Re-solve every sim step vs every second, same flights.
        for period in (0.0, 1.0):
            settings = TrackingSettings(replan_period=period)
            rows = [fly(MpcTrackingController(lim, settings=settings), t, r, args.duration) for t, r in flights]
            solves = sum(r["solves"] for r in rows)
            wall = sum(r["controller_wall"] for r in rows)
            sim_time = args.duration * len(rows)
            print(f"[{preset}] re-solve every {'step' if period == 0 else f'{period:g} s'}: "
                  f"min height {min(r['min_height'] for r in rows):.1f} m, mean speed "
                  f"{np.mean([r['mean_speed'] for r in rows]):.2f} m/s, guard {sum(r['guard'] for r in rows)}, "
                  f"fallbacks {sum(r['fallbacks'] for r in rows)}, {solves / sim_time:.1f} solves per sim s, "
                  f"controller CPU {1e3 * wall / sim_time:.1f} ms per sim s")
    print("target p95 <= 20 ms for the default solver:", "met" if overall_ok else "NOT met")
    return 0


if __name__ == "__main__":
    sys.exit(main())
