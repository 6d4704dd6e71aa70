#!/usr/bin/env python3
"""HEDAC solver timing, and a simplified closed loop to tune the diffusion length.

    source scripts/env.sh
    python bench/bench_hedac.py                 # 500x500 and 1000x1000 (a few minutes on 2 cores)
    python bench/bench_hedac.py --sizes 500     # one size
    python bench/bench_hedac.py --tune          # closed-loop eta for several L (about a minute)

Solver benchmark: per grid size, a rectangle (the DCT solve) and an irregular domain (an
ellipse with two no-fly holes: the method ``auto`` picks, and PCG for comparison), each
against SuperLU factored once (factorisation time and per-solve time) and against
``scipy.sparse.linalg.spsolve`` of the same matrix on every step. Prints times and ratios.

Tuning (--tune): the default scenario's flight area and prior (terrain_server) on the
10 m planning grid, one Matrice 210 at 10 m/s following the turning law, an image every
2 s removing 80 % of m in a disc of the X5S footprint's area at 55 m (a crude stand-in
for the sensing model), for 1500 s; the same for the lawnmower baseline. Prints eta.
"""
from __future__ import annotations

import argparse
import math
import time

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from hedac_planner.hedac import DEFAULT_ALPHA, DEFAULT_BETA, HedacSolver, neumann_laplacian
from sar_common.grid import GridSpec

ALPHA, BETA = DEFAULT_ALPHA, DEFAULT_BETA


def best_of(fn, repeat: int, clock=time.perf_counter) -> float:
    """The least of ``repeat`` timings of ``fn()`` on ``clock`` (wall by default; best of,
    since other jobs share the cores)."""
    times = []
    for _ in range(repeat):
        t0 = clock()
        fn()
        times.append(clock() - t0)
    return min(times)


def irregular_mask(n: int) -> np.ndarray:
    y, x = np.mgrid[0:n, 0:n] / n
    mask = (x - 0.5) ** 2 / 0.47**2 + (y - 0.5) ** 2 / 0.4**2 < 1.0
    mask &= (x - 0.35) ** 2 + (y - 0.45) ** 2 > 0.06**2
    mask &= ~((np.abs(x - 0.65) < 0.05) & (np.abs(y - 0.6) < 0.08))
    return mask


def bench_size(n: int, repeat: int) -> None:
    grid = GridSpec(0.0, 0.0, 10.0, n, n)
    rng = np.random.default_rng(0)
    m = rng.random(grid.shape)
    h = grid.resolution
    for label, mask in (("rectangle", np.ones(grid.shape, bool)), ("irregular", irregular_mask(n))):
        cells = int(mask.sum())
        print(f"\n{n} x {n} grid, {label} domain ({cells} cells), L = {math.sqrt(ALPHA / BETA):.0f} m, h = {h:g} m")
        t0 = time.perf_counter()
        solver = HedacSolver(grid, ALPHA, BETA, mask)
        setup = time.perf_counter() - t0
        ours = best_of(lambda: solver.solve(m), repeat)
        print(f"  ours ({solver.method}): set-up {setup:8.3f} s, solve {ours * 1e3:9.2f} ms")
        A = (sp.identity(cells) * BETA + neumann_laplacian(mask) * (ALPHA / h**2)).tocsc()
        b = m[mask]
        t0 = time.perf_counter()
        lu = spla.splu(A, permc_spec="MMD_AT_PLUS_A")
        factor = time.perf_counter() - t0
        lu_solve = best_of(lambda: lu.solve(b), repeat)
        print(f"  splu factor-once: factor {factor:8.3f} s, solve {lu_solve * 1e3:9.2f} ms "
              f"(L+U nnz {lu.L.nnz + lu.U.nnz:,})")
        if solver.method != "pcg":
            pcg = HedacSolver(grid, ALPHA, BETA, mask, method="pcg")
            t0 = time.perf_counter()
            pcg.solve(m)  # cold: starts from the preconditioner applied to m
            cold, cold_iters = time.perf_counter() - t0, pcg.iterations
            m_next = m.copy()
            m_next[n // 3 : n // 3 + 7, n // 3 : n // 3 + 7] *= 0.2  # about one image's change
            t0 = time.perf_counter()
            pcg.solve(m_next)  # warm: starts from the previous u
            warm = time.perf_counter() - t0
            print(f"  pcg (DCT-preconditioned): cold {cold * 1e3:9.2f} ms ({cold_iters} it), "
                  f"warm {warm * 1e3:9.2f} ms ({pcg.iterations} it)")
        t0 = time.perf_counter()
        spla.spsolve(A, b)
        direct = time.perf_counter() - t0
        print(f"  spsolve per step: {direct * 1e3:9.2f} ms")
        print(f"  ratios: spsolve/ours {direct / ours:8.1f}x, splu-solve/ours {lu_solve / ours:6.2f}x, "
              f"(splu factor + 1500 solves)/(ours set-up + 1500 solves) "
              f"{(factor + 1500 * lu_solve) / (setup + 1500 * ours):6.2f}x")


# --------------------------------------------------------------------------- tuning
def tune(lengths: list[float], duration: float) -> None:
    import shapely
    from shapely.geometry import Polygon

    from hedac_planner.hedac import Resampler
    from hedac_planner.lawnmower import LawnmowerPath, footprint_width, line_spacing, plan_lawnmower
    from hedac_planner.route import predict_route
    from sar_common.presets import camera_spec, uav_limits

    from terrain_server.scenario import default_scenario_path, load_scenario, prior_density, working_grid

    scenario = load_scenario(default_scenario_path())
    fine = working_grid(scenario, 5.0, 50.0)
    grid = fine.resampled(10.0)
    m0 = Resampler(fine, grid)(prior_density(scenario, fine))
    area = Polygon(scenario.flight_area)
    x, y = grid.meshgrid()
    mask = shapely.contains_xy(area, x, y) & np.isfinite(m0)
    m0 = np.where(mask, m0, 0.0)
    total = m0.sum()
    limits = uav_limits("matrice_210_v2")
    camera = camera_spec("zenmuse_x5s")
    height = 55.0
    along = 2 * height * math.tan(camera.vertical_fov / 2)
    radius = math.sqrt(footprint_width(camera, height) * along / math.pi)
    v, omega = limits.horizontal_speed_max, limits.yaw_rate_max
    print(f"default scenario: {grid.width} x {grid.height} cells of 10 m, {int(mask.sum())} in the flight area; "
          f"image disc radius {radius:.1f} m every {camera.capture_interval:g} s, 80 % detection; {duration:g} s")

    def fly(next_position) -> list[float]:
        m = m0.copy()
        px, py, heading = 0.0, 0.0, -math.pi / 2
        etas = []
        for k in range(1, int(duration) + 1):
            px, py, heading = next_position(m, px, py, heading)
            if k % int(camera.capture_interval) == 0:
                m[np.hypot(x - px, y - py) <= radius] *= 0.2
            if k % 500 == 0:
                etas.append(1.0 - m.sum() / total)
        return etas

    inside = lambda qx, qy: shapely.contains_xy(area, qx, qy)
    for length in lengths:
        solver = HedacSolver(grid, length**2, 1.0, mask)

        def hedac_step(m, px, py, heading):
            u = solver.solve(m)
            route = predict_route(solver.gradient_function(u), px, py, heading, v, omega, 0.5, 2, inside,
                                  min_gradient=1e-12 * np.nanmax(u) / 10.0)
            return tuple(route[-1])

        t0 = time.perf_counter()
        etas = fly(hedac_step)
        print(f"  HEDAC L = {length:5.0f} m: eta at 500/1000/1500 s = "
              + " / ".join(f"{e:.3f}" for e in etas) + f"   ({time.perf_counter() - t0:.1f} s)")

    # The baseline over the zones (where the prior is); the closed loop with the MPC and the
    # guard is bench/compare_planners.py.
    path = LawnmowerPath(plan_lawnmower(area, [], [line_spacing(camera, height, 0.2)], np.zeros(2),
                                        zones=[z.polygon for z in scenario.zones])[0])
    state = {"progress": 0.0}

    def lawnmower_step(m, px, py, heading):
        route, state["progress"] = path.route_ahead(px, py, state["progress"], 3 * v, v * 0.5, 30.0)
        return tuple(route[2])

    etas = fly(lawnmower_step)
    print("  lawnmower (20 % side overlap): eta at 500/1000/1500 s = " + " / ".join(f"{e:.3f}" for e in etas))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", type=int, nargs="+", default=[500, 1000])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--tune", action="store_true")
    parser.add_argument("--lengths", type=float, nargs="+", default=[50, 100, 150, 200, 300, 500])
    parser.add_argument("--duration", type=float, default=1500.0)
    args = parser.parse_args()
    if args.tune:
        tune(args.lengths, args.duration)
        return
    for n in args.sizes:
        bench_size(n, args.repeat)


if __name__ == "__main__":
    main()
