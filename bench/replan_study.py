"""How often the MPC should re-solve: eta, limits, fallbacks and cost per replan period.

    python bench/replan_study.py [--duration 300] [--periods 0 0.5 1 2] [--steep-relief 1200]

Flies the default mission over DDS for each ``replan_period`` of the MPC controller, on the
built-in terrain and on a steeper one (``builtin_relief``), and prints one row per run:
eta, limit violations, fallbacks, guard interventions, solves, the lowest and mean height
above the terrain, the controller's CPU per simulated second and the loop's real-time
factor. The table behind the default (src/mpc_controller/README.md) comes from here.
"""
from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from sar_mission.harness import run_mission
from sar_mission.mission_config import default_mission_path, load_mission


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=300.0, help="simulated seconds per run")
    parser.add_argument("--periods", type=float, nargs="+", default=[0.0, 0.5, 1.0, 2.0])
    parser.add_argument("--steep-relief", type=float, default=1200.0, help="builtin_relief of the steep case [m]")
    args = parser.parse_args()
    print("| terrain | replan_period [s] | eta | violations | fallbacks | guard interventions | solves | "
          "min / mean AGL [m] | controller CPU [ms/sim s] | loop RTF |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for terrain, relief in (("default (400 m relief)", None), (f"steep ({args.steep_relief:g} m relief)", args.steep_relief)):
        for period in args.periods:
            config = load_mission(default_mission_path())
            config.end_sim_time = args.duration
            config.end_eta_target = 1.0
            for uav in config.uavs:
                config.nodes.setdefault(f"controller_{uav.id}", {})["replan_period"] = period
            if relief is not None:
                config.nodes.setdefault("terrain_server", {})["builtin_relief"] = relief
            with tempfile.TemporaryDirectory() as tmp:
                result = run_mission(config, Path(tmp) / "run", progress=False, report=True)
            summary = result.summary or {}
            uav = (summary.get("uavs") or {}).get(config.uavs[0].id, {})
            ctrl = uav.get("controller", {})
            agl = uav.get("height_above_terrain_m", {})
            rtf = result.cpu_window_sim_s / result.cpu_window_wall_s if result.cpu_window_wall_s else 0.0
            cpu = result.cpu_ms_per_sim_s.get(f"controller_{config.uavs[0].id}", float("nan"))
            print(f"| {terrain} | {period:g} | {summary.get('final_eta', float('nan')):.4f} | "
                  f"{summary.get('violation_count')} | {ctrl.get('fallbacks')} | {ctrl.get('guard_interventions')} | "
                  f"{ctrl.get('solves')} | {agl.get('min_after_first_reach', agl.get('min', float('nan'))):.1f} / "
                  f"{agl.get('mean', float('nan')):.1f} | {cpu:.1f} | {rtf:.1f} |"
                  + ("" if result.ok else f" FAILED: {result.reason.splitlines()[0]}"), flush=True)


if __name__ == "__main__":
    main()
