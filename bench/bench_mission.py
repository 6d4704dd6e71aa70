"""Real-time factor of a whole mission over DDS, where its time goes, and the loop's limit.

    python bench/bench_mission.py [--duration 300] [--config MISSION.yaml] [--controller mpc|simple]
                                  [--executor events|single|both] [--compose no|yes|both]
                                  [--no-core-loop]

Flies the mission (default: the built-in scenario) through the harness, every node in its
own process, for a fixed simulated duration, and prints:

- the real-time factor of the simulated loop (first step to the end; start-up excluded)
  and of the whole run (start-up included), with eta, limit violations and recording losses;
- per node, CPU milliseconds per simulated second (its whole process group, DDS threads
  included);
- per lockstep step, the simulator's wall time in each phase: its own work, waiting for the
  coverage node's acknowledgements, waiting for the setpoints; the last split into the
  controllers' own step time and the rest (DDS delivery both ways and the executors);
- with ``--compose yes|both``, the same for every node in one process
  (``run_mission --compose``), beside the process-per-node graph;
- the same mission's cores in one process without DDS (sar_mission.core_loop, same
  parameters and seed): the loop's limit on this machine, and the graph's ratio to it.

Absolute figures differ a lot between machines of this kind: run bench/sim_uav_steps.py and
bench/bench_mpc.py beside it and report them together.
"""
from __future__ import annotations

import argparse
import json
import os
import tempfile
from pathlib import Path
from typing import Any

from sar_mission.harness import MissionResult, run_mission
from sar_mission.mission_config import default_mission_path, load_mission

TARGET_RTF = 50.0


def recorded_figures(mcap_path: Path, uav_ids: list[str]) -> dict[str, Any]:
    """From one pass over the recording: the simulator's last ``phases`` event (mean wall
    seconds per step per phase) and each controller's last mean step time [s]."""
    from mcap_ros2.reader import read_ros2_messages

    phases: dict[str, float] = {}
    controller_step: dict[str, float] = {}
    status_topics = {f"/{uav}/controller/status": uav for uav in uav_ids}
    for message in read_ros2_messages(str(mcap_path), topics=["/mission/events", *status_topics]):
        topic = message.channel.topic
        if topic in status_topics:
            values = {kv.key: kv.value for kv in message.ros_msg.values}
            if "step_time_mean_ms" in values:
                controller_step[status_topics[topic]] = float(values["step_time_mean_ms"]) * 1e-3
            continue
        event = json.loads(message.ros_msg.data)
        if event.get("source") == "sim_uav" and event.get("event") == "phases":
            phases = event["wall_s_per_step"]
    return {"phases": phases, "controller_step": controller_step}


def fly(config_path: Path, duration: float, controller: str | None, executor: str,
        compose: bool = False) -> tuple[MissionResult, dict]:
    """One graph run with ``SAR_EXECUTOR=executor`` (``compose``: all nodes in one process);
    the result and the figures read from its MCAP."""
    config = load_mission(config_path)
    config.end_sim_time = duration
    config.end_eta_target = 1.0
    if controller:
        config.controller = controller
    previous = os.environ.get("SAR_EXECUTOR")
    os.environ["SAR_EXECUTOR"] = executor
    try:
        with tempfile.TemporaryDirectory() as tmp:
            result = run_mission(config, Path(tmp) / "run", progress=False, report=True, compose=compose)
            figures = recorded_figures(result.run_dir / "mission.mcap", config.uav_ids)
    finally:
        if previous is None:
            os.environ.pop("SAR_EXECUTOR", None)
        else:
            os.environ["SAR_EXECUTOR"] = previous
    return result, figures


def loop_rtf(result: MissionResult) -> float:
    return result.cpu_window_sim_s / result.cpu_window_wall_s if result.cpu_window_wall_s > 0 else 0.0


def report(label: str, result: MissionResult, figures: dict[str, Any]) -> None:
    summary = result.summary or {}
    rtf_all = result.sim_time / result.wall_time if result.wall_time > 0 else 0.0
    print(f"\n== {label}: {result.sim_time:.1f} simulated s in {result.wall_time:.1f} wall s"
          f"{'' if result.ok else ' (FAILED: ' + result.reason.splitlines()[0] + ')'}")
    print(f"real-time factor {loop_rtf(result):.1f}x over the simulated loop, {rtf_all:.1f}x with start-up; "
          f"target {TARGET_RTF:.0f}x (ratio {loop_rtf(result) / TARGET_RTF:.2f})")
    print(f"eta {summary.get('final_eta', float('nan')):.4f}, limit violations {summary.get('violation_count')}, "
          f"recording losses {(summary.get('recording_losses') or {}).get('total')}")
    cpu = result.cpu_ms_per_sim_s
    total = sum(cpu.values())
    print(f"CPU ms per simulated s over {result.cpu_window_sim_s:.0f} s (sum {total:.1f}; 2 cores give "
          f"{2000.0 / total if total else 0:.0f}x at most):")
    for name, ms in sorted(cpu.items(), key=lambda item: -item[1]):
        print(f"  {name:<18} {ms:8.2f}  ({100.0 * ms / total if total else 0.0:4.1f} %)")
    phases = figures["phases"]
    if phases:
        step = sum(phases.values())
        controller = max(figures["controller_step"].values(), default=0.0)
        wait = phases.get("wait_setpoints", 0.0)
        print(f"lockstep step, wall ms (sum {1e3 * step:.3f}):")
        print(f"  sim's own work            {1e3 * phases.get('work', 0.0):8.3f}")
        print(f"  wait for coverage ack     {1e3 * phases.get('wait_ack', 0.0):8.3f}")
        print(f"  wait for setpoints        {1e3 * wait:8.3f}")
        print(f"    controller's own step   {1e3 * controller:8.3f}")
        print(f"    DDS delivery, executors {1e3 * max(wait - controller, 0.0):8.3f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=300.0, help="simulated seconds")
    parser.add_argument("--config", type=Path, default=None, help="mission YAML (default: the built-in scenario)")
    parser.add_argument("--controller", choices=["mpc", "simple"], default=None)
    parser.add_argument("--executor", choices=["events", "single", "both"], default="events",
                        help="the nodes' executor (SAR_EXECUTOR); both: one run each, side by side")
    parser.add_argument("--compose", choices=["no", "yes", "both"], default="no",
                        help="yes: every node in one process (run_mission --compose); both: one run each")
    parser.add_argument("--no-core-loop", action="store_true", help="skip the in-process limit")
    args = parser.parse_args()
    config_path = args.config or default_mission_path()
    executors = ["events", "single"] if args.executor == "both" else [args.executor]
    layouts = {"no": [False], "yes": [True], "both": [False, True]}[args.compose]
    graph_rtf = {}
    for compose in layouts:
        for executor in executors:
            label = f"{executor}, {'composed (one process)' if compose else 'one process per node'}"
            result, figures = fly(config_path, args.duration, args.controller, executor, compose)
            report(f"graph, {label}", result, figures)
            graph_rtf[label] = loop_rtf(result)
    if len(graph_rtf) > 1:
        first = next(iter(graph_rtf))
        for label, rtf in list(graph_rtf.items())[1:]:
            ratio = rtf / graph_rtf[first] if graph_rtf[first] > 0 else float("nan")
            print(f"\n{label} / {first}: {ratio:.2f}x")
    if args.no_core_loop:
        return
    from sar_mission.core_loop import core_loop_figures

    config = load_mission(config_path)
    config.end_eta_target = 1.0
    if args.controller:
        config.controller = args.controller
    try:
        core = core_loop_figures(config, args.duration)
    except ValueError as exc:  # a mission the core loop does not cover (images, MAVLink, ...)
        print(f"\ncore loop: not available for this mission ({exc})")
        return
    print(f"\n== core loop (one process, no DDS): real-time factor {core['rtf']:.1f}x, eta {core['eta']:.4f}")
    for name, ms in core["ms_per_sim_s"].items():
        print(f"  {name:<18} {ms:8.2f} wall ms per simulated s")
    for label, rtf in graph_rtf.items():
        print(f"graph ({label}) / core loop: {rtf / core['rtf']:.2f}")


if __name__ == "__main__":
    main()
