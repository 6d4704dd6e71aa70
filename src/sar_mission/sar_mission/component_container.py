"""Every node of a mission in one process: what ``run_mission --compose`` starts.

The Python counterpart of ``rclcpp_components``' ``component_container``: each node is
built from its class with its own ``--ros-args`` (parameter file, namespace), exactly as
its ``ros2 run`` process would get them, and the nodes still talk over topics (rclpy has
no intra-process transport, so messages go through DDS shared memory as between
processes) and are recorded to MCAP by the recorder node among them.

One EventsExecutor (the graph's default, ``sar_common.ros.node_main``) spins every node
in the main thread, except the simulator: its lockstep loop dispatches its own wait set
(``sim_uav.fast_wait``) and blocks between steps, so it runs in a thread of its own.

Stopping (SIGINT or SIGTERM, as the harness sends): the simulator stops first (waiting for
its readers' acknowledgements), then each node's ``finish(executor)`` and ``close()`` run
(recorder last: its finish spins the executor until what its readers hold is taken) and
each waits for its own acknowledgements, while the context is valid.
Exit codes follow ``node_main``: 0, 1 (a node failed), 2 (a parameter was refused).
"""
from __future__ import annotations

import argparse
import importlib
import json
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from sar_common.ros.node_main import EXIT_BAD_PARAMETER, EXIT_FAILED, EXIT_OK, acknowledge_before_close, default_executor
from sar_common.ros.params import ParameterError
from sar_mission.mission_config import node_arguments

# (package, executable) -> "module:NodeClass": the class each entry point's main() builds
COMPONENTS = {
    ("mission_recorder", "mcap_recorder"): "mission_recorder.recorder_node:McapRecorderNode",
    ("terrain_server", "terrain_server"): "terrain_server.terrain_server_node:TerrainServer",
    ("coverage_tracker", "coverage_node"): "coverage_tracker.coverage_node:CoverageNode",
    ("hedac_planner", "hedac_planner"): "hedac_planner.hedac_planner_node:HedacPlanner",
    ("hedac_planner", "lawnmower_planner"): "hedac_planner.lawnmower_planner_node:LawnmowerPlanner",
    ("mpc_controller", "mpc_controller"): "mpc_controller.mpc_controller_node:MpcControllerNode",
    ("mpc_controller", "simple_controller"): "mpc_controller.simple_controller_node:SimpleControllerNode",
    ("yolo_detector", "yolo_detector"): "yolo_detector.detector_node:DetectorNode",
    ("sim_uav", "sim_uav"): "sim_uav.sim_uav_node:SimUav",
    ("sar_live_view", "viz_node"): "sar_live_view.viz_node:VizNode",
    ("sar_live_view", "live_view"): "sar_live_view.live_view_node:LiveViewNode",
}
SIMULATOR = ("sim_uav", "sim_uav")
RECORDER = ("mission_recorder", "mcap_recorder")
RECORDER_READY_TIMEOUT_S = 30.0  # [wall s] for the recorder to subscribe to every topic before the simulation
SIMULATOR_STOP_TIMEOUT_S = 10.0  # [wall s] for the simulator thread to return after a stop request


def component_class(package: str, executable: str) -> type[Node]:
    """The node class behind ``ros2 run <package> <executable>``."""
    try:
        module_name, class_name = COMPONENTS[(package, executable)].split(":")
    except KeyError:
        known = ", ".join(f"{p}/{e}" for p, e in COMPONENTS)
        raise ValueError(f"{package}/{executable} cannot be composed (composable: {known})") from None
    return getattr(importlib.import_module(module_name), class_name)


def read_spec(path: Path) -> list[dict[str, str]]:
    """The nodes to compose: a JSON list of {name, package, executable, params_file, namespace}."""
    entries = json.loads(path.read_text(encoding="utf-8"))
    for entry in entries:
        missing = {"name", "package", "executable", "params_file"} - set(entry)
        if missing:
            raise ValueError(f"{path}: node entry {entry} lacks {sorted(missing)}")
    return entries


class _Simulation(threading.Thread):
    """The simulator's lockstep loop in a thread; ``error`` holds what stopped it abnormally."""

    def __init__(self, node: Any) -> None:
        super().__init__(name="sim_uav", daemon=True)
        self.node = node
        self.error: BaseException | None = None

    def run(self) -> None:
        from sim_uav.fast_wait import ShutdownRequested

        try:
            self.node.run()
        except ShutdownRequested:
            pass
        except BaseException as exc:  # noqa: BLE001 - reported by the main thread
            self.error = exc


def _wait_for_recorder(recorder: Any, executor: Any, stop: threading.Event) -> None:
    """Spin until the recorder subscribes to every topic published so far (bounded)."""
    deadline = time.monotonic() + RECORDER_READY_TIMEOUT_S
    while not stop.is_set() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
        if not recorder.unrecorded_topics():
            return
    missing = recorder.unrecorded_topics()
    if missing:
        recorder.get_logger().warning(f"simulation starts before the recorder subscribed to {', '.join(missing)}")


def compose(entries: list[dict[str, str]]) -> int:
    """Build, spin and stop the nodes of ``entries``; returns the process exit code."""
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    logger = rclpy.logging.get_logger("component_container")
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    nodes: list[tuple[dict[str, str], Node]] = []
    simulator = recorder = None
    code = EXIT_OK
    try:
        for entry in entries:
            key = (entry["package"], entry["executable"])
            try:
                node_class = component_class(*key)
                node = node_class(cli_args=node_arguments(entry["params_file"], entry.get("namespace", "")),
                                  use_global_arguments=False)
            except (ParameterError, ParameterException) as exc:
                logger.fatal(f"{entry['name']}: bad parameter: {exc}")
                return EXIT_BAD_PARAMETER
            except Exception as exc:  # noqa: BLE001 - whatever stops a start is reported, then we exit
                logger.fatal(f"{entry['name']}: cannot start: {exc}")
                return EXIT_FAILED
            nodes.append((entry, node))
            if key == SIMULATOR:
                simulator = node
            elif key == RECORDER:
                recorder = node
        executor = default_executor()
        spun = [node for _, node in nodes if node is not simulator]
        for node in spun:
            executor.add_node(node)
        if recorder is not None:
            _wait_for_recorder(recorder, executor, stop)
        simulation = _Simulation(simulator) if simulator is not None else None
        if simulation is not None:
            simulation.start()
        while not stop.is_set() and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
            failed = [entry["name"] for entry, node in nodes if getattr(node, "failed", False)]
            if failed or (simulation is not None and simulation.error is not None):
                logger.fatal(f"stopping: {', '.join(failed) or 'sim_uav'} failed"
                             + (f" ({simulation.error!r})" if simulation and simulation.error else ""))
                code = EXIT_FAILED
                break
        if simulation is not None:
            simulator.request_stop()
            simulation.join(timeout=SIMULATOR_STOP_TIMEOUT_S)
            simulator.close()
        ordered = [node for node in spun if node is not recorder] + ([recorder] if recorder is not None else [])
        for node in ordered:
            finish = getattr(node, "finish", None)
            if callable(finish):
                finish(executor)
            close = getattr(node, "close", None)
            if callable(close):
                close()
            acknowledge_before_close(node)
    finally:
        for _, node in reversed(nodes):
            try:
                node.destroy_node()
            except Exception:  # noqa: BLE001 - best effort at shutdown
                pass
        rclpy.try_shutdown()
    return code


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--spec", type=Path, required=True,
                        help="JSON list of {name, package, executable, params_file, namespace}")
    args, _ros_args = parser.parse_known_args(argv)
    try:
        entries = read_spec(args.spec)
        for entry in entries:
            component_class(entry["package"], entry["executable"])
    except (OSError, ValueError) as exc:
        print(f"component_container: {exc}", file=sys.stderr)
        return EXIT_BAD_PARAMETER
    return compose(entries)


if __name__ == "__main__":
    sys.exit(main())
