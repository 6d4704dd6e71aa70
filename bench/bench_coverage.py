#!/usr/bin/env python3
"""Benchmark: coverage update per image with terrain occlusion (coverage_tracker).

Scene: a 2 m grid over 2 km x 2 km (1000 x 1000 cells) of synthetic rough terrain
(fractal spectrum, about 40 m standard deviation, steep small-scale relief), a Zenmuse X5S
55 m above the terrain at random positions and headings.

Measured:
- vectorised: ``sensing.sense`` (footprint window, FOV pyramid, slant-range GSD, recall,
  ray-marched line of sight) + ``CoverageState.add_image``, per image;
- baseline: a straightforward per-cell Python loop over the same bounding window (FOV test,
  range, GSD, recall lookup, and a scalar ray march with a scalar bilinear DEM lookup that
  stops at the first blocking sample; no "clears the highest terrain" cut-off). It is run on
  a random subset of the window's cells and extrapolated to the whole window; its results on
  that subset are compared with the vectorised ones.

Run: ``source scripts/env.sh && python bench/bench_coverage.py [--images N] [--subset K]``
"""
from __future__ import annotations

import argparse
import math
import time

import numpy as np

from sar_common.grid import GridSpec
from sar_common.presets import camera_spec

from coverage_tracker import sensing
from coverage_tracker.coverage import CoverageState
from coverage_tracker.recall import RecallTable


def rough_terrain(grid: GridSpec, seed: int = 7) -> np.ndarray:
    """Fractal terrain: power-law spectrum (slope -3.2 in amplitude^2), 40 m std, plus 1 m cell noise."""
    rng = np.random.default_rng(seed)
    ky = np.fft.fftfreq(grid.height)[:, None]
    kx = np.fft.rfftfreq(grid.width)[None, :]
    k = np.hypot(kx, ky)
    k[0, 0] = 1.0
    amplitude = k ** -1.6
    amplitude[0, 0] = 0.0
    spectrum = amplitude * (rng.normal(size=k.shape) + 1j * rng.normal(size=k.shape))
    z = np.fft.irfft2(spectrum, s=grid.shape)
    z *= 40.0 / z.std()
    return z + rng.normal(0.0, 1.0, grid.shape)


def baseline_cell(grid, elev, cam, rot, spec, table, i, j, step):
    """Per-cell detection probability, plain Python: eq. (1) with a scalar ray march."""
    x = grid.origin_x + (j + 0.5) * grid.resolution
    y = grid.origin_y + (i + 0.5) * grid.resolution
    z = float(elev[i, j])
    rx, ry, rz = x - cam[0], y - cam[1], z - cam[2]
    lx = rx * rot[0][0] + ry * rot[1][0] + rz * rot[2][0]
    ly = rx * rot[0][1] + ry * rot[1][1] + rz * rot[2][1]
    lz = rx * rot[0][2] + ry * rot[1][2] + rz * rot[2][2]
    if not (lz > 0 and abs(lx) <= lz * math.tan(spec.horizontal_fov / 2) and abs(ly) <= lz * math.tan(spec.vertical_fov / 2)):
        return 0.0
    rng = math.sqrt(rx * rx + ry * ry + rz * rz)
    gsd = 100.0 * rng * max(2 * math.tan(spec.horizontal_fov / 2) / spec.image_width,
                            2 * math.tan(spec.vertical_fov / 2) / spec.image_height)
    if gsd > table.max_gsd_cm:
        return 0.0
    recall = float(table.recall[0])
    for lo, r in zip(table.gsd_min_cm, table.recall):
        if gsd >= lo:
            recall = float(r)
    dist = math.hypot(rx, ry)
    if dist > 0:
        ux, uy, slope = -rx / dist, -ry / dist, -rz / dist
        k = 1
        while k * step < dist - 1e-9:
            s = k * step
            px, py, pz = x + ux * s, y + uy * s, z + slope * s
            fr = min(max((py - grid.origin_y) / grid.resolution - 0.5, 0.0), grid.height - 1.0)
            fc = min(max((px - grid.origin_x) / grid.resolution - 0.5, 0.0), grid.width - 1.0)
            r0, c0 = min(int(fr), grid.height - 2), min(int(fc), grid.width - 2)
            a, b = fr - r0, fc - c0
            t = (elev[r0, c0] * (1 - a) * (1 - b) + elev[r0, c0 + 1] * (1 - a) * b
                 + elev[r0 + 1, c0] * a * (1 - b) + elev[r0 + 1, c0 + 1] * a * b)
            if t > pz + sensing.DEFAULT_CLEARANCE:
                return 0.0
            k += 1
    return recall


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--images", type=int, default=40)
    parser.add_argument("--subset", type=int, default=400, help="baseline cells per image")
    parser.add_argument("--baseline-images", type=int, default=5)
    args = parser.parse_args()

    grid = GridSpec(0.0, 0.0, 2.0, 1000, 1000)
    elev = rough_terrain(grid)
    spec = camera_spec("zenmuse_x5s")
    table = RecallTable.load()
    prior = np.full(grid.shape, 1.0)
    state = CoverageState(grid, prior)
    rng = np.random.default_rng(1)
    poses = []
    for _ in range(args.images):
        x, y = rng.uniform(300, 1700, 2)
        poses.append((np.array([x, y, float(grid.sample_bilinear(elev, x, y)) + 55.0]), rng.uniform(-np.pi, np.pi)))

    print(f"grid {grid.width} x {grid.height} cells of {grid.resolution} m; terrain std {elev.std():.1f} m, "
          f"range {np.ptp(elev):.0f} m; camera {spec.name} 55 m above terrain; {args.images} images")
    sensing.sense(grid, elev, *poses[0], spec, table)  # warm-up
    times, window_cells, fov_cells, seen_cells, hidden = [], [], [], [], []
    for cam, yaw in poses:
        t0 = time.perf_counter()
        s = sensing.sense(grid, elev, cam, yaw, spec, table)
        state.add_image("uav0", s.rows, s.cols, s.p)
        times.append(time.perf_counter() - t0)
        no_occ = sensing.sense(grid, elev, cam, yaw, spec, table, occlusion=False)
        window_cells.append(s.p.size)
        fov_cells.append(int(np.count_nonzero(no_occ.seen)))
        seen_cells.append(int(np.count_nonzero(s.seen)))
        hidden.append(int(np.count_nonzero(no_occ.seen & ~s.seen)))
    times = np.array(times)
    cells = np.array(window_cells)
    vec_per_cell = times.sum() / cells.sum()
    print(f"vectorised: {1e3 * np.median(times):.2f} ms median, {1e3 * times.mean():.2f} ms mean, "
          f"{1e3 * times.max():.2f} ms max per image (sense + add_image)")
    print(f"  window {int(np.median(cells))} cells median, in FOV {int(np.median(fov_cells))}, "
          f"hidden by terrain {100.0 * sum(hidden) / max(sum(fov_cells), 1):.1f} % of in-FOV cells")
    print(f"  {1.0 / vec_per_cell / 1e6:.2f} M window cells/s, {sum(fov_cells) / times.sum() / 1e6:.2f} M in-FOV cells/s")

    base_times, base_cells, mismatches, checked, in_fov_checked = 0.0, 0, 0, 0, 0
    step = grid.resolution * sensing.DEFAULT_RAY_STEP_FRACTION
    for cam, yaw in poses[: args.baseline_images]:
        s = sensing.sense(grid, elev, cam, yaw, spec, table)
        rot = sensing.nadir_optical_rotation(yaw).tolist()
        # A uniform random sample of the window's cells: its mean time per cell, times the
        # window's cell count, estimates the loop over the whole window.
        flat = rng.choice(s.p.size, size=min(args.subset, s.p.size), replace=False)
        t0 = time.perf_counter()
        values = [
            baseline_cell(grid, elev, cam, rot, spec, table, s.rows.start + a, s.cols.start + b, step)
            for a, b in zip(*np.unravel_index(flat, s.p.shape))
        ]
        dt = time.perf_counter() - t0
        checked += flat.size
        in_fov_checked += int(np.count_nonzero(s.seen.ravel()[flat]))
        mismatches += int(np.count_nonzero(np.array(values) != s.p.ravel()[flat]))
        base_times += dt / flat.size * s.p.size
        base_cells += s.p.size
    base_per_cell = base_times / base_cells
    print(f"baseline (per-cell Python loop, {args.subset} cells x {args.baseline_images} images, extrapolated "
          f"to the whole window): {1e3 * base_per_cell * np.median(cells):.0f} ms per image, "
          f"{1.0 / base_per_cell / 1e3:.1f} k window cells/s")
    print(f"  agreement with the vectorised model on the sampled cells: {checked - mismatches}/{checked} "
          f"({in_fov_checked} of them seen)")
    print(f"speed ratio (baseline / vectorised): {base_per_cell / vec_per_cell:.0f}x")
    # What the node does on the whole grid after each capture besides the update itself.
    t0 = time.perf_counter()
    for _ in range(10):
        state.eta()
    t_eta = (time.perf_counter() - t0) / 10
    t0 = time.perf_counter()
    for _ in range(10):
        np.ascontiguousarray(np.where(state.domain, state.undetected(), np.nan), dtype=np.float32).tobytes()
    t_m = (time.perf_counter() - t0) / 10
    print(f"whole-grid work per capture in the node ({grid.width * grid.height} cells): eta() {1e3 * t_eta:.2f} ms, "
          f"m field to float32 bytes {1e3 * t_m:.1f} ms")
    print(f"eta after {args.images} images: {state.eta():.4f}")


if __name__ == "__main__":
    main()
