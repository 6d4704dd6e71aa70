"""Real-time factor of the default single-UAV mission, all nodes over DDS.

    python bench/bench_mission.py [--duration 300] [--controller mpc|simple]

Runs the default scenario through the harness for a fixed simulated duration and prints
simulated seconds per wall second against the 50x target.
"""
from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from sar_mission.harness import run_mission
from sar_mission.mission_config import default_mission_path, load_mission

TARGET_RTF = 50.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=300.0, help="simulated seconds")
    parser.add_argument("--controller", choices=["mpc", "simple"], default="mpc")
    parser.add_argument("--planner", choices=["hedac", "lawnmower"], default="hedac")
    args = parser.parse_args()
    config = load_mission(default_mission_path())
    config.end_sim_time = args.duration
    config.end_eta_target = 1.0
    config.controller = args.controller
    config.planner = args.planner
    with tempfile.TemporaryDirectory() as tmp:
        result = run_mission(config, Path(tmp) / "run", progress=False, report=False)
    rtf = result.sim_time / result.wall_time if result.wall_time > 0 else 0.0
    print(f"mission {args.planner}+{args.controller}: {result.sim_time:.1f} simulated s in "
          f"{result.wall_time:.1f} wall s (nodes' start-up included)")
    print(f"real-time factor {rtf:.1f}x; target {TARGET_RTF:.0f}x; ratio to target {rtf / TARGET_RTF:.2f}")
    if not result.ok:
        print(f"mission did not finish cleanly: {result.reason}")


if __name__ == "__main__":
    main()
