#!/usr/bin/env python3
"""Built-in karst terrain generation: CPU time per square, against a numpy FFT of its size.

    source scripts/env.sh
    python bench/bench_terrain.py                 # 2 km and 4 km squares at 5 m (a few seconds)
    python bench/bench_terrain.py --sides 2000    # one side [m]

The terrain server generates the default scenario's DEM at start-up, so this is start-up time.
Per square: best-of-``--repeat`` process CPU seconds of ``generate_karst_terrain`` (best of, since
other jobs share the cores), the cost per cell, and the ratio to a complex 2-D FFT of the same
grid (a calibration on the same machine: the ratio is what to compare between machines).
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from bench_hedac import best_of  # bench/ is the script's directory, so on sys.path
from sar_common.grid import GridSpec
from terrain_server.builtin_terrain import generate_karst_terrain


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sides", type=float, nargs="+", default=[2000.0, 4000.0], help="square sides [m]")
    parser.add_argument("--spacing", type=float, default=5.0, help="cell size [m]")
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    generate_karst_terrain(GridSpec(0.0, 0.0, args.spacing, 4, 4), seed=3)  # warm imports and the FFT plan
    print(f"{'side [m]':>9} {'cells':>9} {'terrain CPU [s]':>16} {'per cell [us]':>14} {'FFT2 CPU [s]':>13} {'ratio':>7}")
    for side in args.sides:
        n = int(round(side / args.spacing))
        grid = GridSpec(-side / 2.0, -side / 2.0, args.spacing, n, n)
        terrain = best_of(lambda: generate_karst_terrain(grid, seed=3), args.repeat, time.process_time)
        field = np.random.default_rng(0).standard_normal((n, n))
        fft = best_of(lambda: np.fft.fft2(field), args.repeat, time.process_time)
        print(f"{side:9.0f} {n * n:9d} {terrain:16.3f} {1e6 * terrain / (n * n):14.2f} {fft:13.4f} {terrain / fft:7.1f}")


if __name__ == "__main__":
    main()
