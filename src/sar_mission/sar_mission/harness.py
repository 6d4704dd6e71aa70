"""The scripted mission harness: one command runs a whole simulated search mission.

    run_mission [--config mission.yaml] [--out DIR] [--planner hedac|lawnmower] ...

It starts every node in its own process from the mission YAML (package defaults merged
with what the mission implies), records the run to MCAP, shows progress, stops when the
mission's end condition is met (simulated time, eta target, or flight endurance) or when a
node fails, stops every process cleanly, and writes the report into the output folder:
``mission.mcap``, ``summary.json``, plots, ``mission.yaml`` (resolved), ``params/``, ``logs/``.
No ``launch`` package is needed; ``launch/search_mission.launch.py`` is the ``ros2 launch``
equivalent for real ROS 2 installs.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import random
import sys
import threading
import time
import uuid
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import yaml

from sar_common.dds_profile import use_profile, with_default_profile
from sar_mission.mission_config import (
    MissionConfig,
    MissionConfigError,
    default_mission_path,
    load_mission,
    mavlink_port,
    node_arguments,
    node_parameters,
    process_specs,
    resolved_parameters,
    role_process_specs,
    sensing_model,
    sim_end_wait_s,
    split_role_parameters,
    ONBOARD_RECORDER,
    SPLIT_STARTUP_TIMEOUT_S,
)
from sar_mission.link_profile import write_link_profile
from sar_mission.link_watch import LinkWatch, parse_event, simulator_finished, stall_reason
from sar_mission.processes import ExecutableNotFound, NodeProcess, find_executable, stop_all


GROUND_SETTLE_BEFORE_STOP_S = 2.0  # [wall s] the ground's recorder takes what the aircraft sent last
ANCHOR_TIMEOUT_S = 120.0  # [wall s] for the terrain server's search area (MAVLink vehicles' home)
RECORDER_NODE = "mcap_recorder"
RECORDER_READY_TIMEOUT_S = 60.0  # [wall s] for the nodes to come up and the recorder to subscribe to them
GROUND_GATE = "coverage_node"  # the simulator waits for its /search/status (sim_uav wait_for_coverage_ack)
MONITOR_STOP_TIMEOUT_S = 10.0  # [wall s] for the monitor's spin thread to return (spin_once waits 0.1 s)
SIM_END_MARGIN_S = 10.0  # [wall s] beyond the simulator's own end wait before it is stopped
# what the onboard harness prints while its simulator has not ended 2 s after the mission's end
AWAITING_SIMULATOR_END = "to end (it first hands the ground any captures it still holds)"
ONBOARD_LINGER_S = 5.0  # [wall s] an aircraft's nodes stay up after the end: the ground takes the last samples
# [wall s] at the end, the detectors' answers to their last images are awaited while they keep
# coming; this long without one, the rest is given up (a detector answers an image in ~1 s)
DETECTION_DRAIN_IDLE_S = 20.0


@dataclass
class MissionResult:
    run_dir: Path
    ok: bool
    reason: str
    sim_time: float
    eta: float
    wall_time: float
    exit_codes: dict[str, int | None] = field(default_factory=dict)
    summary: dict[str, Any] = field(default_factory=dict)
    # CPU milliseconds per simulated second of each process, from the first simulated step
    # to the end (start-up excluded), and the simulated seconds that window spans.
    cpu_ms_per_sim_s: dict[str, float] = field(default_factory=dict)
    cpu_window_sim_s: float = 0.0
    cpu_window_wall_s: float = 0.0  # the same window in wall seconds: its ratio is the loop's real-time factor


HARNESS_PROCESS = "harness"  # this process: the mission monitor's DDS reader and the polling loop


class CpuMeter:
    """CPU time of each process over a window of simulated time (start-up excluded), this
    harness process among them (it reads the first UAV's pose)."""

    def __init__(self) -> None:
        self._start: tuple[float, dict[str, float]] | None = None
        self._end: tuple[float, dict[str, float]] | None = None
        self._wall: list[float] = []

    @staticmethod
    def _sample(processes: list[NodeProcess]) -> dict[str, float]:
        sample = {p.name: cpu for p in processes if (cpu := p.cpu_seconds()) is not None}
        sample[HARNESS_PROCESS] = time.process_time()  # every thread of this process
        return sample

    @property
    def started(self) -> bool:
        return self._start is not None

    def start(self, sim_time: float, processes: list[NodeProcess]) -> None:
        self._start = (sim_time, self._sample(processes))
        self._wall = [time.monotonic()]

    def stop(self, sim_time: float, processes: list[NodeProcess]) -> None:
        if self._start is not None and self._end is None:
            self._end = (sim_time, self._sample(processes))
            self._wall.append(time.monotonic())

    @property
    def wall_window(self) -> float:
        return self._wall[1] - self._wall[0] if len(self._wall) == 2 else 0.0

    def per_sim_second(self) -> tuple[dict[str, float], float]:
        """({process: CPU ms per simulated s}, window in simulated s)."""
        if self._start is None or self._end is None or self._end[0] <= self._start[0]:
            return {}, 0.0
        window = self._end[0] - self._start[0]
        return ({name: 1e3 * (cpu - self._start[1][name]) / window
                 for name, cpu in self._end[1].items() if name in self._start[1]}, window)


def _write_params(path: Path, params: dict[str, Any]) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", encoding="utf-8") as handle:
        yaml.safe_dump({"/**": {"ros__parameters": params}}, handle, sort_keys=True)
    return path


COMPOSED_PROCESS = "component_container"


def build_processes(config: MissionConfig, run_dir: Path, env: dict[str, str], run_id: str,
                    compose: bool = False, role: str = "all", uavs: list[str] | None = None) -> list[NodeProcess]:
    """The node processes of the mission on a host of ``role`` (``uavs``: the aircraft of an
    onboard host), recorder first and simulator last (start order).
    With ``compose``, one process (``component_container``) holding every node."""
    if compose and config.autopilot == "mavlink":
        raise MissionConfigError("--compose runs the simulated autopilot only (the MAVLink bridge and its "
                                 "vehicle simulators run as processes of their own)")
    if compose and role != "all":
        raise MissionConfigError("--compose runs the whole graph in one process: use it with --role all")
    domain_id = int(env.get("ROS_DOMAIN_ID", "0") or 0)
    implied = node_parameters(config, run_dir, run_id, domain_id)
    specs = process_specs(config) if role == "all" else role_process_specs(config, role, uavs)
    if role != "all":
        split_role_parameters(config, implied, uavs if role == "onboard" else None)
    processes, components = [], []
    for name, package, executable, config_file, namespace in specs:
        params = resolved_parameters(config, implied, name, package, config_file)
        params_file = _write_params(run_dir / "params" / f"{name}.yaml", params)
        components.append({"name": name, "package": package, "executable": executable,
                           "params_file": str(params_file), "namespace": namespace})
        command = [str(find_executable(package, executable)), *node_arguments(str(params_file), namespace)]
        if name == ONBOARD_RECORDER:
            command += ["-r", f"__node:={ONBOARD_RECORDER}"]
        processes.append(NodeProcess(name, command, run_dir / "logs" / f"{name}.log", env))
    if compose:
        spec = run_dir / "params" / "components.json"
        spec.write_text(json.dumps(components, indent=2), encoding="utf-8")
        command = [str(find_executable("sar_mission", "component_container")), "--spec", str(spec)]
        return [NodeProcess(COMPOSED_PROCESS, command, run_dir / "logs" / f"{COMPOSED_PROCESS}.log", env)]
    if config.autopilot == "mavlink":
        local = {s.name for s in specs}
        processes += [p for p in _vehicle_sim_processes(config, run_dir, env, domain_id)
                      if f"bridge_{p.name[len(VEHICLE_SIM_PREFIX):]}" in local]
    return processes


def link_environment(env: dict[str, str], run_dir: Path, peers: list[str]) -> Path:
    """Point every node of this host at the link profile for ``peers`` (written into the run
    folder): UDPv4 only, unicast discovery (sar_mission.link_profile)."""
    profile = write_link_profile(run_dir / "fastdds_link.xml", peers)
    use_profile(env, profile)
    env.pop("ROS_LOCALHOST_ONLY", None)
    env.pop("ROS_AUTOMATIC_DISCOVERY_RANGE", None)  # the profile's peers are the discovery
    return profile


VEHICLE_SIM_PREFIX = "vehicle_sim_"
VEHICLE_SIM_SPACING = 5.0  # [m] east between the UAVs' start points, as sim_uav's start_spacing


def _vehicle_sim_processes(config: MissionConfig, run_dir: Path, env: dict[str, str], domain_id: int) -> list[NodeProcess]:
    """One MAVLink autopilot simulator per UAV (not ROS nodes). Their ``--home`` is added
    when the search area's anchor is known (:func:`_vehicle_home_args`)."""
    from sar_common.presets import uav_limits

    out = []
    for index, uav in enumerate(config.uavs):
        lim = uav_limits(uav.preset)
        command = [
            str(find_executable("sim_uav", "mavlink_vehicle_sim")),
            "--listen", f"udpin:127.0.0.1:{mavlink_port(domain_id, index)}",
            "--uav", uav.preset, "--camera", uav.camera, "--system-id", "1",
            # take off as fast as sim_uav climbs: the eta of both autopilots stays comparable
            "--param", f"MPC_TKO_SPEED={lim.vertical_speed_max}",
        ]
        name = f"{VEHICLE_SIM_PREFIX}{uav.id}"
        out.append(NodeProcess(name, command, run_dir / "logs" / f"{name}.log", env))
    return out


def _vehicle_home_args(anchor: Any, index: int, terrain: Any = None, terrain_file: Path | None = None) -> list[str]:
    """``--home`` of UAV ``index``: the search area's anchor, moved east like sim_uav's starts.
    With ``terrain`` ((grid, elevation, anchor) of /terrain/elevation, saved at
    ``terrain_file``) the home is on the terrain there, as sim_uav starts, and the
    simulator's ground is that terrain (``--terrain``), not a plane at the home altitude."""
    x, y = index * VEHICLE_SIM_SPACING, 0.0
    lat, lon, _ = anchor.to_geodetic(x, y, 0.0)
    alt = anchor.altitude
    args = []
    if terrain is not None and terrain_file is not None:
        grid, elevation, terrain_anchor = terrain
        tx, ty, _ = terrain_anchor.to_enu(lat, lon)
        ground = float(grid.sample_bilinear(elevation, float(tx), float(ty)))
        if math.isfinite(ground):
            alt = terrain_anchor.altitude + ground
        args = ["--terrain", str(terrain_file)]
    return ["--home", f"{float(lat):.9f}", f"{float(lon):.9f}", f"{alt:.3f}"] + args


class MissionMonitor:
    """A small rclpy node that follows the simulated time and /search/status for progress and
    end conditions. The simulated time is the stamp of ``sim_uav_id``'s pose (every
    ``pose_period``, 0.5 s): all UAVs share the simulator's clock, and /clock would wake this
    process at every step for nothing the end condition or the progress line need.

    With ``uav_ids`` (wall-time missions, e.g. the MAVLink autopilot: no /clock) the mission
    time is the wall time since the first pose of any of those UAVs. It also keeps the
    search area's anchor (:meth:`wait_for_anchor`).
    """

    def __init__(self, domain_id: int, uav_ids: list[str] | None = None,
                 link_watch: LinkWatch | None = None, sim_uav_id: str | None = None,
                 detector_uav_ids: list[str] | None = None) -> None:
        import rclpy
        from rclpy.context import Context
        from geometry_msgs.msg import PoseStamped
        from std_msgs.msg import String
        from sar_interfaces.msg import CameraCapture, DetectionArray, RasterField, SearchArea, SearchStatus

        from sar_common import cdr, names
        from sar_common.ros import qos
        from sar_common.ros.conversions import anchor_from_msg, raster_from_msg, take_message, time_to_seconds
        from sar_common.ros.node_main import default_executor

        self._context = Context()
        rclpy.init(context=self._context, domain_id=domain_id)
        self._node = rclpy.create_node("mission_monitor", context=self._context)
        self.sim_time = 0.0
        self.eta = 0.0
        self.status_valid = True
        self.images = 0
        self.anchor = None
        self._wall_clock = bool(uav_ids)
        self._first_pose: float | None = None  # monotonic wall time (wall-clock missions)
        self._lock = threading.Lock()
        self.poses_heard: Counter[str] = Counter()  # decoded poses per UAV id, those ignored not counted
        self._anchor_event = threading.Event()
        self.terrain = None  # (GridSpec, elevation, GeoAnchor) of /terrain/elevation (MAVLink missions)
        self._terrain_event = threading.Event()

        def on_status(msg: SearchStatus) -> None:
            with self._lock:
                self.eta = max(self.eta, msg.eta)
                self.status_valid = msg.valid
                self.images = msg.images_total

        def on_area(msg: SearchArea) -> None:
            try:
                anchor = anchor_from_msg(msg.anchor)
            except ValueError:
                return
            with self._lock:
                self.anchor = anchor
            self._anchor_event.set()

        self._node.create_subscription(SearchArea, names.SEARCH_AREA, on_area, qos.LATCHED)
        if uav_ids:  # the MAVLink vehicle simulators fly over the mission's terrain
            def on_terrain(msg: RasterField) -> None:
                try:
                    grid, values = raster_from_msg(msg)
                    terrain = (grid, values, anchor_from_msg(msg.anchor))
                except ValueError:
                    return
                with self._lock:
                    self.terrain = terrain
                self._terrain_event.set()

            self._node.create_subscription(RasterField, names.TERRAIN_ELEVATION, on_terrain, qos.LATCHED)
        self.link_watch = link_watch
        self._watching_link = True
        self.link_events: list[dict[str, Any]] = []
        self.aircraft_finished: dict[str, float] = {}  # uav id -> simulated time its simulator finished at
        watched = set(link_watch.uav_ids) if link_watch is not None else set()
        if link_watch is not None:
            events_pub = self._node.create_publisher(String, names.MISSION_EVENTS, qos.LATCHED)

            def publish_link_events(events: list[dict[str, Any]]) -> None:
                for event in events:
                    event = {"source": "link_watch", **event}
                    self.link_events.append(event)
                    events_pub.publish(String(data=json.dumps(event, sort_keys=True)))
                    print(f"[mission] link: {event}", flush=True)

            def poll_link() -> None:
                with self._lock:
                    if not self._watching_link:
                        return
                    events = link_watch.poll(time.monotonic())
                publish_link_events(events)

            self._node.create_timer(0.5, poll_link)

            # An aircraft that ended its mission during a link cut sends no pose after it: its
            # simulator's 'finished' event (published once the ground acknowledged the held
            # captures) says it is over, and that its link is back.
            def on_event(msg: String) -> None:
                event = parse_event(msg.data)
                finished = simulator_finished(event) if event is not None else None
                if finished is None:
                    return
                t, flown = finished
                restored = []
                with self._lock:
                    for uav_id in flown:
                        if uav_id in watched:
                            self.aircraft_finished[uav_id] = t
                            if self._watching_link:
                                restored.append(link_watch.heard(uav_id, time.monotonic(), t))
                publish_link_events([e for e in restored if e is not None])

            self._node.create_subscription(String, names.MISSION_EVENTS, on_event, qos.LATCHED)
        # One pose subscription per UAV heard (raw, decoded by sar_common.cdr): the simulated
        # time, the wall-clock mission's start, the link watch. The pose comes every
        # pose_period (2 Hz); the odometry would wake this process at every step.
        for uav_id in sorted(set(uav_ids or []) | watched | ({sim_uav_id} if sim_uav_id else set())):
            def on_pose(data: bytes, uav_id: str = uav_id) -> None:
                msg = take_message(data, cdr.POSE_STAMPED, self._node.get_logger(), f"ignoring {uav_id}'s pose")
                if msg is None:
                    return
                stamp = time_to_seconds(msg.header.stamp)
                with self._lock:
                    self.poses_heard[uav_id] += 1
                    if self._wall_clock and self._first_pose is None:
                        self._first_pose = time.monotonic()
                    if not self._wall_clock and uav_id == sim_uav_id:
                        self.sim_time = max(self.sim_time, stamp)
                    watching = uav_id in watched and self._watching_link
                    event = link_watch.heard(uav_id, time.monotonic(), stamp) if watching else None
                if event is not None:
                    publish_link_events([event])

            self._node.create_subscription(PoseStamped, names.uav_topic(uav_id, names.POSE), on_pose,
                                           qos.RELIABLE, raw=True)
        self._node.create_subscription(SearchStatus, names.SEARCH_STATUS, on_status, qos.RELIABLE)
        # The latest capture and the latest image answered per UAV with a detector, by stamp
        # (raw: only the header is read), for the wait at the end (wait_for_detections).
        self.last_capture_ns: dict[str, int] = {}
        self.last_detected_ns: dict[str, int] = {}
        self._last_detection_wall = time.monotonic()
        for uav_id in detector_uav_ids or []:
            self._node.create_subscription(
                CameraCapture, names.uav_topic(uav_id, names.CAMERA_CAPTURE),
                self._latest_stamp_into(self.last_capture_ns, uav_id, "capture"), qos.CAPTURES, raw=True)
            self._node.create_subscription(
                DetectionArray, names.uav_topic(uav_id, names.DETECTIONS),
                self._latest_stamp_into(self.last_detected_ns, uav_id, "detections", answered=True), qos.RELIABLE,
                raw=True)
        self._executor = default_executor(self._context)
        self._executor.add_node(self._node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _latest_stamp_into(self, latest_ns: dict[str, int], uav_id: str, what: str,
                           answered: bool = False) -> Callable[[bytes], None]:
        """A raw subscription's callback keeping ``latest_ns[uav_id]``, the newest header stamp
        [ns] of ``uav_id``'s ``what``; ``answered``: a detector's answer (times the drain).
        Bytes without a readable header are logged and skipped."""
        from sar_common import cdr

        def on_message(data: bytes) -> None:
            try:
                stamp_ns = cdr.header_stamp_ns(data)
            except cdr.CdrDecodeError as exc:
                self._node.get_logger().error(f"ignoring {uav_id}'s {what}: {exc}", throttle_duration_sec=5.0)
                return
            with self._lock:
                latest_ns[uav_id] = max(latest_ns.get(uav_id, -1), stamp_ns)
                if answered:
                    self._last_detection_wall = time.monotonic()

        return on_message

    def _spin(self) -> None:
        while not self._stop.is_set() and self._context.ok():
            try:
                self._executor.spin_once(timeout_sec=0.1)
            except Exception:  # context shut down while spinning
                break

    def snapshot(self) -> tuple[float, float, bool, int]:
        with self._lock:
            if self._wall_clock and self._first_pose is not None:
                self.sim_time = time.monotonic() - self._first_pose
            return self.sim_time, self.eta, self.status_valid, self.images

    def unanswered_captures(self) -> dict[str, float]:
        """Per UAV with a detector whose latest capture is newer than its latest answered image,
        that capture's stamp [s]."""
        with self._lock:
            return {uav_id: stamp / 1e9 for uav_id, stamp in self.last_capture_ns.items()
                    if self.last_detected_ns.get(uav_id, -1) < stamp}

    def wait_for_detections(self, idle_timeout: float) -> dict[str, float]:
        """Until every detector answered its UAV's latest capture, while answers keep coming
        (at most ``idle_timeout`` wall seconds without one); what is still unanswered."""
        with self._lock:
            self._last_detection_wall = time.monotonic()
        while True:
            missing = self.unanswered_captures()
            with self._lock:
                idle = time.monotonic() - self._last_detection_wall
            if not missing or idle > idle_timeout:
                return missing
            time.sleep(0.05)

    def finished_aircraft(self) -> dict[str, float]:
        """The aircraft whose simulator announced its end (ground role), with its simulated time."""
        with self._lock:
            return dict(self.aircraft_finished)

    def links_lost(self) -> dict[str, float]:
        """The aircraft whose link is down now (:meth:`LinkWatch.lost`); empty without a watch."""
        with self._lock:
            return self.link_watch.lost() if self.link_watch is not None else {}

    def stop_link_watch(self) -> None:
        """The mission is over: the aircraft going quiet now is no link loss."""
        with self._lock:
            self._watching_link = False

    def wait_for_anchor(self, timeout: float) -> Any:
        """The search area's anchor (GeoAnchor); None if it did not come within ``timeout`` s."""
        self._anchor_event.wait(timeout)
        with self._lock:
            return self.anchor

    def wait_for_terrain(self, timeout: float) -> Any:
        """(grid, elevation, anchor) of the terrain server's elevation; None if it did not come
        within ``timeout`` s (only MAVLink missions subscribe to it)."""
        self._terrain_event.wait(timeout)
        with self._lock:
            return self.terrain

    def wait_for_recorder(self, node_count: int, records: Callable[[str], bool], timeout: float,
                          give_up: Callable[[], bool] = lambda: False) -> list[str]:
        """Wait until ``node_count`` nodes besides this one are up and the recorder subscribes
        to every topic they publish that ``records`` selects: what the simulation publishes
        from its first step on is then recorded. Returns what is still missing at ``timeout``
        or when ``give_up()`` says so (a node exited)."""
        deadline = time.monotonic() + timeout
        while True:
            missing = self._unrecorded(node_count, records)
            if not missing or time.monotonic() >= deadline or give_up():
                return missing
            time.sleep(0.1)

    def _unrecorded(self, node_count: int, records: Callable[[str], bool]) -> list[str]:
        node = self._node
        up = [n for n, _ in node.get_node_names_and_namespaces() if n != node.get_name()]
        if len(up) < node_count:
            return [f"{node_count - len(up)} of {node_count} nodes"]
        missing = []
        for topic, _ in node.get_topic_names_and_types():
            if not records(topic):
                continue
            if not any(i.node_name != node.get_name() for i in node.get_publishers_info_by_topic(topic)):
                continue
            if not any(i.node_name == RECORDER_NODE for i in node.get_subscriptions_info_by_topic(topic)):
                missing.append(topic)
        return missing

    def close(self) -> None:
        """Stop the spin thread first, then destroy the node: destroying it while the other
        thread spins could wait forever for a publisher still in use (a harness hung there
        once after its mission had ended, in a busy CI run)."""
        import rclpy

        self._stop.set()
        self._thread.join(timeout=MONITOR_STOP_TIMEOUT_S)
        try:
            if self._thread.is_alive():  # a callback that does not return: leave the node to the exit
                print(f"[mission] warning: the monitor's thread did not stop within {MONITOR_STOP_TIMEOUT_S:.0f} s",
                      file=sys.stderr, flush=True)
            else:
                self._executor.shutdown(timeout_sec=1.0)
                self._node.destroy_node()
        finally:
            rclpy.shutdown(context=self._context)


def recorder_topic_filter(run_dir: Path) -> Callable[[str], bool]:
    """The recorder's include/exclude filter, from the parameters the harness wrote for it."""
    from mission_recorder.selection import TopicFilter

    with open(run_dir / "params" / f"{RECORDER_NODE}.yaml", encoding="utf-8") as handle:
        params = yaml.safe_load(handle)["/**"]["ros__parameters"]
    return TopicFilter(params.get("topics_include") or [], params.get("topics_exclude") or [])


def _await_simulator_end(simulators: list[NodeProcess], end_wait_s: float, progress: bool) -> None:
    """An onboard simulator ends by itself just after the mission's end, once the ground has
    acknowledged every capture (at most ``end_wait_s``, sim_uav ``ground_link_end_wait``): it
    is not stopped before, or the captures held through a link cut would die with it."""
    for process in simulators:
        if process.wait(2.0):
            continue
        if progress:  # it may only be flying its last simulated second on a slow machine
            print(f"[mission] waiting up to {end_wait_s:.0f} s for {process.name} {AWAITING_SIMULATOR_END}", flush=True)
        process.wait(end_wait_s + SIM_END_MARGIN_S)


def _progress_line(sim_time: float, end_time: float, eta: float, images: int, wall: float) -> str:
    rtf = sim_time / wall if wall > 0 else 0.0
    return (
        f"[mission] t = {sim_time:7.1f} / {end_time:.0f} s   eta = {eta:6.4f}   "
        f"images = {images:5d}   real-time factor = {rtf:5.1f}x"
    )


def random_domain_id() -> int:
    """A ROS_DOMAIN_ID in 100-200 for one run (a mission, a benchmark), so that two at once
    on one machine rarely share one (the tests' own domains live in network namespaces)."""
    return random.Random(os.getpid() ^ time.time_ns()).randint(100, 200)


def run_mission(
    config: MissionConfig,
    run_dir: Path,
    domain_id: int | None = None,
    stall_timeout: float = 60.0,
    progress: bool = True,
    report: bool = True,
    compose: bool = False,
    role: str = "all",
    uavs: list[str] | None = None,
    peers: list[str] | None = None,
) -> MissionResult:
    """Run one mission to its end condition and write its report; never leaves processes behind.
    ``compose``: every node in one process (:mod:`sar_mission.component_container`).

    ``role`` (``all``, ``ground``, ``onboard`` with ``uavs``) runs this host's share of the
    graph (mission_config.role_process_specs); ``peers`` (the other hosts' addresses) give
    every node the link profile. The ground role records and reports and marks each link
    gap; an onboard host stops at the end (or when its simulator finishes)."""
    run_dir = run_dir.resolve()
    run_dir.mkdir(parents=True, exist_ok=True)
    with open(run_dir / "mission.yaml", "w", encoding="utf-8") as handle:
        yaml.safe_dump(config.to_dict(), handle, sort_keys=False)
    if domain_id is None:
        domain_id = random_domain_id()
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    env["PYTHONUNBUFFERED"] = "1"
    if peers:
        profile = link_environment(env, run_dir, peers)
        # this process's own participant (the monitor) is on the link too: same profile, read by
        # Fast DDS when the process's first participant is made
        use_profile(os.environ, profile)
    else:
        with_default_profile(env)
        # the monitor's participant too: with Fast DDS's 3 s announcements it could discover
        # the recorder and the simulator seconds late (a process that made a participant
        # already keeps the profile it had)
        with_default_profile(os.environ)
    env.setdefault("MPLCONFIGDIR", str(run_dir / ".mplconfig"))
    run_id = f"{config.name}-{uuid.uuid4().hex[:8]}"
    end_time = config.end_time()

    processes = build_processes(config, run_dir, env, run_id, compose, role, uavs)
    # composed, the container orders the start and the stop (recorder first in, last out)
    # itself; an aircraft's host has no recorder (the ground records)
    if not compose and processes and processes[0].name == RECORDER_NODE:
        recorder, nodes = processes[0], processes[1:]
    else:
        recorder, nodes = None, processes
    simulator_names = {p.name for p in nodes
                       if p.name == "sim_uav" or p.name.startswith((VEHICLE_SIM_PREFIX, "bridge_"))}
    # The first node to start only once the recorder hears every node before it: the
    # simulator, which starts the mission; on the ground, the coverage node (started last),
    # without which the aircraft's simulator does not start.
    gate_names = simulator_names
    if role == "ground":
        nodes = [p for p in nodes if p.name != GROUND_GATE] + [p for p in nodes if p.name == GROUND_GATE]
        gate_names = {GROUND_GATE}
    watch = LinkWatch(config.uav_ids) if role == "ground" else None
    detector_uav_ids = [p.name.removeprefix("detector_") for p in nodes if p.name.startswith("detector_")]
    monitor = MissionMonitor(domain_id, config.uav_ids if config.autopilot == "mavlink" else None, watch,
                             sim_uav_id=config.uav_ids[0], detector_uav_ids=detector_uav_ids)
    wall_start = time.monotonic()
    cpu_meter = CpuMeter()
    reason, ok = "", False
    sim_time = eta = 0.0
    try:
        if recorder is not None:
            recorder.start()
            time.sleep(1.0)  # let the recorder discover the graph before the first latched messages
        waited_for_recorder = recorder is None  # composed, or onboard: sim_uav itself waits for the recorder
        for process in nodes:
            if not waited_for_recorder and process.name in gate_names:
                # The simulation starts the mission: before it, the recorder must hear every node.
                waited_for_recorder = True
                started = [recorder] + nodes[:nodes.index(process)]
                missing = monitor.wait_for_recorder(
                    len(started), recorder_topic_filter(run_dir), RECORDER_READY_TIMEOUT_S,
                    give_up=lambda: any(not p.running() for p in started))
                if any(not p.running() for p in started):
                    break  # a node failed at start: the loop below reports it, no simulation
                if missing:
                    print(f"[mission] warning: starting the simulation although the recorder is not yet "
                          f"subscribed to {', '.join(missing)} (their first messages may be missing)",
                          file=sys.stderr, flush=True)
            if process.name.startswith(VEHICLE_SIM_PREFIX):
                # The MAVLink vehicle's home is the search area's anchor (terrain server, started before).
                anchor = monitor.wait_for_anchor(ANCHOR_TIMEOUT_S)
                if anchor is None:
                    raise RuntimeError(f"no {process.name} start: no search area within {ANCHOR_TIMEOUT_S:.0f} s")
                index = config.uav_ids.index(process.name[len(VEHICLE_SIM_PREFIX):])
                terrain = monitor.wait_for_terrain(ANCHOR_TIMEOUT_S)
                terrain_file = run_dir / "vehicle_terrain.npz"
                if terrain is None:
                    print(f"[mission] warning: no /terrain/elevation: {process.name} flies over flat ground "
                          "at the home altitude", file=sys.stderr, flush=True)
                elif not terrain_file.exists():
                    from mavlink_bridge.ground import save_terrain
                    save_terrain(terrain_file, *terrain)
                process.command += _vehicle_home_args(anchor, index, terrain, terrain_file)
            process.start()
        last_progress = 0.0
        last_advance_wall, last_sim_time = time.monotonic(), 0.0
        while True:
            time.sleep(0.1)
            sim_time, eta, valid, images = monitor.snapshot()
            if sim_time > 0.0 and not cpu_meter.started:
                cpu_meter.start(sim_time, processes)
            now = time.monotonic()
            failed = [p for p in processes if not p.running()]
            if role == "onboard" and failed and all(p.returncode == 0 and p.name in simulator_names for p in failed):
                ok, reason = True, f"the simulator finished at {sim_time:.1f} s"
                break
            if failed:
                p = failed[0]
                reason = f"process '{p.name}' exited with code {p.returncode}; last log lines:\n{p.log_tail()}"
                break
            if not valid:
                reason = "the coverage bookkeeping reported an invalid state (see logs/coverage_node.log)"
                break
            if sim_time >= end_time - 1e-6:
                clock = "mission time (wall clock since the first pose)" if config.autopilot == "mavlink" \
                    else "simulated time"
                ok, reason = True, f"{clock} reached {end_time:.0f} s"
                break
            finished = monitor.finished_aircraft() if role == "ground" else {}
            if finished and set(finished) >= set(config.uav_ids):
                ok, reason = True, f"every aircraft's simulator finished (at t = {max(finished.values()):.1f} s)"
                break
            if eta >= config.end_eta_target:
                ok, reason = True, f"eta reached the target {config.end_eta_target}"
                break
            if sim_time > last_sim_time:
                last_sim_time, last_advance_wall = sim_time, now
            elif now - last_advance_wall > (stall_timeout if sim_time > 0.0 or role == "all"
                                            else SPLIT_STARTUP_TIMEOUT_S):  # the other hosts may start later
                reason = stall_reason(sim_time, stall_timeout, monitor.links_lost())
                break
            if progress and now - last_progress >= 2.0:
                print(_progress_line(sim_time, end_time, eta, images, now - wall_start), flush=True)
                last_progress = now
    except KeyboardInterrupt:
        reason = "interrupted by the user"
    except Exception as exc:  # a harness bug must still stop the nodes and close the recording
        reason = f"harness error: {exc!r}"
    finally:
        wall_time = time.monotonic() - wall_start
        monitor.stop_link_watch()
        sim_time, eta, _, images = monitor.snapshot()
        cpu_meter.stop(sim_time, processes)
        # Freeze the graph (simulator first), then stop the nodes and, last, the recorder.
        # Each node waits before its writers go until every reader acknowledged what it
        # published (sar_common.ros.node_main), and the recorder takes what its readers hold
        # before it closes: no settle time is needed, but on the ground, whose recorder
        # also takes what the aircraft's hosts sent last.
        if role == "onboard" and ok:
            _await_simulator_end([p for p in nodes if p.name == "sim_uav"], sim_end_wait_s(config), progress)
            time.sleep(ONBOARD_LINGER_S)
        simulators = [p for p in nodes if p.name in simulator_names]
        others = [p for p in nodes if p not in simulators]
        exit_codes = stop_all(simulators)
        if ok and detector_uav_ids:  # what the detectors were sent is answered and recorded before they stop
            unanswered = monitor.wait_for_detections(DETECTION_DRAIN_IDLE_S)
            if unanswered:
                print(f"[mission] warning: no detections for the last images of {unanswered} (capture stamps [s]) "
                      f"within {DETECTION_DRAIN_IDLE_S:.0f} s of the last answer; stopping the detectors",
                      file=sys.stderr, flush=True)
        if role == "ground":  # the aircraft's writers are on their own hosts, and stay up a while
            time.sleep(GROUND_SETTLE_BEFORE_STOP_S)
        exit_codes.update(stop_all(others, grace=10.0 if compose else 5.0))
        if recorder is not None:
            exit_codes.update(stop_all([recorder], grace=10.0))
        monitor.close()
    result = MissionResult(run_dir, ok, reason, sim_time, eta, wall_time, exit_codes)
    result.cpu_ms_per_sim_s, result.cpu_window_sim_s = cpu_meter.per_sim_second()
    result.cpu_window_wall_s = cpu_meter.wall_window
    if progress:
        print(_progress_line(sim_time, end_time, eta, images, wall_time), flush=True)
        print(f"[mission] {'finished' if ok else 'FAILED'}: {reason}", flush=True)
    mcap_path = run_dir / "mission.mcap"
    if report and mcap_path.exists():
        from sar_mission.report import write_report

        try:
            result.summary = write_report(
                mcap_path, run_dir, {u.id: u.preset for u in config.uavs}, wall_time_s=wall_time
            )
            losses = result.summary.get("recording_losses") or {}
            if losses.get("total"):
                print(f"[mission] warning: the recorder lost {losses['total']} messages ({losses}); "
                      "see logs/mcap_recorder.log", file=sys.stderr, flush=True)
        except Exception as exc:
            result.ok = False
            result.reason += f"; report failed: {exc!r}"
            print(f"[mission] report failed: {exc!r}", file=sys.stderr, flush=True)
    with open(run_dir / "result.json", "w", encoding="utf-8") as handle:
        json.dump(
            {
                "ok": result.ok,
                "reason": result.reason,
                "sim_time": sim_time,
                "eta": eta,
                "wall_time": wall_time,
                "exit_codes": exit_codes,
                "domain_id": domain_id,
                "run_id": run_id,
                "cpu_ms_per_sim_s": result.cpu_ms_per_sim_s,
                "cpu_window_sim_s": result.cpu_window_sim_s,
                "cpu_window_wall_s": result.cpu_window_wall_s,
                "role": role,
                "uavs": list(uavs or []),
                "peers": list(peers or []),
                "link_events": monitor.link_events,
            },
            handle,
            indent=2,
        )
    return result


def _apply_cli_overrides(config: MissionConfig, args: argparse.Namespace) -> MissionConfig:
    if args.planner:
        config.planner = args.planner
    if args.controller:
        config.controller = args.controller
    if args.duration:
        config.end_sim_time = args.duration
    if args.eta_target:
        config.end_eta_target = args.eta_target
    if args.autopilot:
        config.autopilot = args.autopilot
    if args.live:
        config.live_view = True
    if args.live_port is not None:
        config.live_view_port = args.live_port
    if args.seed is not None:
        config.seed = args.seed
        config.terrain["seed"] = args.seed
    return config


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="run_mission", description=__doc__.splitlines()[0])
    parser.add_argument("--config", type=Path, default=None, help="mission YAML (default: the built-in scenario)")
    parser.add_argument("--out", type=Path, default=None, help="output folder (default: runs/<name>-<time>)")
    parser.add_argument("--planner", choices=["hedac", "lawnmower"], default=None)
    parser.add_argument("--controller", choices=["mpc", "simple"], default=None)
    parser.add_argument("--autopilot", choices=["sim", "mavlink"], default=None,
                        help="sim: sim_uav (lockstep, simulated time); mavlink: a MAVLink vehicle simulator "
                             "behind mavlink_bridge per UAV (UDP loopback, wall time)")
    parser.add_argument("--duration", type=float, default=None,
                        help="end after this simulated time [s] (wall time with --autopilot mavlink)")
    parser.add_argument("--eta-target", type=float, default=None, help="end once eta reaches this")
    parser.add_argument("--seed", type=int, default=None)
    parser.add_argument("--compare", action="store_true", help="fly HEDAC and the lawnmower and compare eta(t)")
    parser.add_argument("--domain-id", type=int, default=None, help="ROS_DOMAIN_ID (default: random 100-200)")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")
    parser.add_argument("--compose", action="store_true",
                        help="every node in one process (component_container), still over topics and recorded")
    parser.add_argument("--live", action="store_true",
                        help="serve every topic to Foxglove while the mission flies (ws://HOST:8765, live_view node)")
    parser.add_argument("--live-port", type=int, default=None, help="port of --live (default 8765; 0 = any free port)")
    parser.add_argument("--role", choices=["all", "ground", "onboard"], default="all",
                        help="this host's share: all (one host), ground (terrain, coverage, planner, recording, "
                             "report) or onboard (an aircraft's vehicle, controller, detector; needs --uav)")
    parser.add_argument("--uav", action="append", default=None, metavar="ID",
                        help="with --role onboard: the aircraft this host carries (repeatable)")
    parser.add_argument("--peer", action="append", default=None, metavar="ADDR",
                        help="IPv4 address of another host of the mission (repeatable): every node gets the "
                             "link's Fast DDS profile (UDP between hosts, unicast discovery of these peers)")
    args = parser.parse_args(argv)

    try:
        config = load_mission(args.config or default_mission_path())
        config = _apply_cli_overrides(config, args)
        sensing_model(config)  # a recall table that does not fit the mission stops it here
        role_process_specs(config, args.role, args.uav)  # refuses a bad --role/--uav pairing
        if args.role != "all" and args.compare:
            raise MissionConfigError("--compare runs two missions in a row on one host: use --role all")
        if args.role != "all" and args.compose:
            raise MissionConfigError("--compose runs the whole graph in one process: use it with --role all")
        if args.peer:
            from sar_mission.link_profile import peer_addresses
            peer_addresses(args.peer)
    except (MissionConfigError, ValueError) as exc:
        print(f"run_mission: {exc}", file=sys.stderr)
        return 2
    out = args.out or Path("runs") / f"{config.name}-{time.strftime('%Y%m%d-%H%M%S')}"
    planners = ["hedac", "lawnmower"] if args.compare else [config.planner]
    results: list[MissionResult] = []
    try:
        for planner in planners:
            config.planner = planner
            run_dir = out / planner if args.compare else out
            print(f"[mission] {config.name}: planner {planner}, controller {config.controller}, "
                  f"{len(config.uavs)} UAV(s), output {run_dir.resolve()}", flush=True)
            if config.live_view:
                print(f"[mission] live view: open ws://localhost:{config.live_view_port} in Foxglove "
                      "(layout docs/foxglove/search_layout.json)", flush=True)
            domain_id = args.domain_id
            if domain_id is None and args.role != "all":  # every host must share it: no random pick
                domain_id = int(os.environ.get("ROS_DOMAIN_ID", "0") or 0)
            results.append(run_mission(config, run_dir, domain_id, progress=not args.quiet,
                                       compose=args.compose, role=args.role, uavs=args.uav, peers=args.peer))
    except (ExecutableNotFound, MissionConfigError) as exc:
        print(f"run_mission: {exc}", file=sys.stderr)
        return 2
    if args.compare and all((r.run_dir / "mission.mcap").exists() for r in results):
        from sar_mission.report import write_report

        write_report(
            results[0].run_dir / "mission.mcap",
            out,
            {u.id: u.preset for u in config.uavs},
            compare_with=[results[1].run_dir / "mission.mcap"],
            labels=planners,
        )
    for result in results:
        summary = result.summary
        print(f"[mission] output: {result.run_dir}")
        if summary:
            from sar_mission.report import summary_line

            rtf = summary.get("real_time_factor")
            print(f"[mission] {summary_line(summary)}, real-time factor "
                  + ("n/a" if rtf is None else f"{rtf:.1f}x"))
    return 0 if all(r.ok for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
