"""Camera rendering speed (sim_uav.camera_render) on the default mission's terrain and people.

Renders captures of the X5S at 50-65 m above people of the default scenario for each
downscale and prints the median and worst wall time per capture, and the ground-point
stage beside casting every pixel's ray exactly (what it replaced).

    python bench/bench_render.py [--downscale 8 6 4] [--captures 8]

Measured on a shared 2-core AMD EPYC (load average about 10, OMP_NUM_THREADS=1), X5S at
downscale 8 (660 x 371), 8 captures over people of the default scenario: CPU time per
capture median 0.17 s, against 0.71 s for the code before (every pixel's ray cast
exactly, every noise octave at every pixel), the same people labelled in 7 of 8 captures
(one borderline visibility) and a mean pixel difference of about 4 grey levels (mostly
the sensor noise's other random draws).
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from coverage_tracker.camera_geometry import intersect_dem, pixel_rays
from coverage_tracker.sensing import nadir_optical_rotation
from sar_common import presets
from sar_mission.core_loop import search_world
from sar_mission.mission_config import default_mission_path, load_mission
from sim_uav.camera_render import ground_points, render_image, scaled_spec, scenario_people


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--downscale", type=float, nargs="+", default=[8.0, 6.0, 4.0])
    ap.add_argument("--captures", type=int, default=8)
    args = ap.parse_args()
    world = search_world(load_mission(default_mission_path()))
    grid, elev = world.terrain.grid, world.terrain.elevation
    people = scenario_people(world.scenario, seed=1)
    camera = presets.camera_spec("zenmuse_x5s")
    for ds in args.downscale:
        rng = np.random.default_rng(1)
        spec = scaled_spec(camera, ds)
        render, cpu, fast, exact = [], [], [], []
        for k in range(args.captures):
            p = people[int(rng.integers(len(people)))]
            x, y = p.x + rng.uniform(-20, 20), p.y + rng.uniform(-20, 20)
            cam = np.array([x, y, float(grid.sample_bilinear(elev, x, y)) + rng.uniform(50, 65)])
            yaw = float(rng.uniform(-np.pi, np.pi))
            c0, t0 = time.process_time(), time.perf_counter()
            render_image(grid, elev, cam, camera, yaw=yaw, people=people, downscale=ds, seed=1, time=2.0 * k)
            t1 = time.perf_counter()
            cpu.append(time.process_time() - c0)
            rot = nadir_optical_rotation(yaw)
            bounds = (float(np.nanmin(elev)), float(np.nanmax(elev)))  # both stages alike
            ground_points(grid, elev, cam, rot, spec, bounds)
            t2 = time.perf_counter()
            uu, vv = np.meshgrid(np.arange(spec.image_width) + 0.5, np.arange(spec.image_height) + 0.5)
            intersect_dem(grid, elev, cam, pixel_rays(uu.ravel(), vv.ravel(), spec, rot), z_bounds=bounds)
            t3 = time.perf_counter()
            render.append(t1 - t0)
            fast.append(t2 - t1)
            exact.append(t3 - t2)
        print(f"downscale {ds:g} ({spec.image_width} x {spec.image_height}): render median {np.median(render):.3f} s, "
              f"max {max(render):.3f} s (CPU {np.median(cpu):.3f} s); ground points {np.median(fast):.3f} s vs every ray exact "
              f"{np.median(exact):.3f} s ({np.median(exact) / np.median(fast):.1f}x)")


if __name__ == "__main__":
    main()
