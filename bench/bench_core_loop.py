"""Real-time factor of the mission's cores in one process, without DDS: the loop's limit.

    python bench/bench_core_loop.py [--duration 300] [--controller mpc|simple]

Flies the default mission with sar_mission.core_loop (the nodes' pure modules, the nodes'
parameters, lockstep order) and prints simulated seconds per wall second and where the
time goes, in wall ms per simulated second per component. bench/bench_mission.py measures
the DDS graph on the same mission: its real-time factor over this one is the graph's
share of the limit.
"""
from __future__ import annotations

import argparse

from sar_mission.core_loop import core_loop_figures
from sar_mission.mission_config import default_mission_path, load_mission


def format_figures(figures: dict) -> list[str]:
    """The figures of sar_mission.core_loop.core_loop_figures as printable lines."""
    lines = [f"core loop: {figures['sim_time']:.1f} simulated s in {figures['wall_time']:.2f} wall s "
             f"(set-up {figures['setup_time']:.2f} s not counted), {figures['steps']} steps, "
             f"{figures['images']} images, eta {figures['eta']:.6f}",
             f"core loop real-time factor {figures['rtf']:.1f}x",
             "wall ms per simulated s:"]
    per = figures["ms_per_sim_s"]
    total = sum(per.values())
    lines += [f"  {name:<10} {ms:8.2f}  ({100.0 * ms / total if total > 0 else 0.0:4.1f} %)" for name, ms in per.items()]
    lines.append(f"  {'total':<10} {total:8.2f}")
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=300.0, help="simulated seconds")
    parser.add_argument("--controller", choices=["mpc", "simple"], default="mpc")
    args = parser.parse_args()
    config = load_mission(default_mission_path())
    config.end_eta_target = 1.0
    config.controller = args.controller
    print("\n".join(format_figures(core_loop_figures(config, args.duration))))


if __name__ == "__main__":
    main()
