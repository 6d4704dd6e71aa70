"""Mission configuration: the mission YAML, validated, and the per-node parameters it implies.

The mission YAML (``config/default_mission.yaml``) says what to fly; each node's own
defaults live in its package's ``config/<node>.yaml``. :func:`node_parameters` merges the
two (package defaults < values the mission implies < the mission's ``nodes:`` overrides)
so that the harness and the launch file start the same graph.
"""
from __future__ import annotations

import copy
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import yaml

from mpc_controller.node_config import ControllerNodeConfig
from sar_common import names, presets
from sar_common.parameters import field_default
from sim_uav.loop import LoopConfig

PLANNERS = ("hedac", "lawnmower")
CONTROLLERS = ("mpc", "simple")
# sim: sim_uav flies every UAV in lockstep on simulated time. mavlink: per UAV a PX4-like
# MAVLink autopilot simulator (mavlink_vehicle_sim) behind a mavlink_bridge, over UDP on
# loopback, every node on wall time (use_sim_time false, planner/controllers free running).
AUTOPILOTS = ("sim", "mavlink")
MAVLINK_PORT_BASE = 14700        # UDP ports MAVLINK_PORT_BASE .. + MAVLINK_PORT_SPAN - 1
MAVLINK_PORT_SPAN = 300
MAVLINK_MAX_UAVS = 10            # ports per run


class MissionConfigError(ValueError):
    """The mission YAML cannot be flown; the message names the offending key."""


@dataclass(frozen=True)
class UavConfig:
    id: str
    preset: str
    camera: str
    goal_height: float  # [m] above terrain; the minimum is the scenario's (scenario_min_height)


@dataclass(frozen=True)
class CameraConfig:
    """``mission.camera``: simulated images (sim_uav) and the YOLO detector in the loop."""

    images: bool = False        # sim_uav renders camera/image_raw at each capture
    downscale: float = 8.0      # rendered resolution = preset's / downscale (GSD x downscale)
    detector: bool = False      # one yolo_detector per UAV (implies images)


def _camera(entry: Any, where: str) -> CameraConfig:
    """Validate ``mission.camera`` (absent: no images, no detector)."""
    if entry is None:
        return CameraConfig()
    if not isinstance(entry, dict):
        raise MissionConfigError(f"{where}: mission.camera must be a mapping like "
                                 f"{{images: false, downscale: 8, detector: false}}, got {entry!r}")
    unknown = sorted(set(entry) - {"images", "downscale", "detector"})
    if unknown:
        raise MissionConfigError(f"{where}: mission.camera: unknown key(s) {unknown}; known: images, downscale, detector")
    flags = {}
    for key in ("images", "detector"):
        value = entry.get(key, False)
        if not isinstance(value, bool):
            raise MissionConfigError(f"{where}: mission.camera.{key} must be true or false, got {value!r}")
        flags[key] = value
    downscale = _positive(entry.get("downscale", 8.0), f"{where}: mission.camera.downscale")
    if not 1.0 <= downscale <= 256.0:
        raise MissionConfigError(f"{where}: mission.camera.downscale must be in [1, 256] "
                                 f"(1 = the camera's full resolution), got {downscale}")
    return CameraConfig(images=flags["images"] or flags["detector"], downscale=downscale, detector=flags["detector"])


def _multiple_of(value: float, step: float) -> bool:
    """Whether ``value`` is a whole number (at least 1) of ``step``s, to within 1e-6 of a step."""
    ratio = value / step
    return round(ratio) >= 1 and abs(ratio - round(ratio)) <= 1e-6


def _live_view(mission: dict[str, Any], where: str) -> tuple[bool, bool, int]:
    """``mission.viz`` (bool) and ``mission.live_view`` (bool or ``{enabled, port}``)."""
    viz = mission.get("viz", True)
    if not isinstance(viz, bool):
        raise MissionConfigError(f"{where}: mission.viz must be true or false, got {viz!r}")
    entry = mission.get("live_view", False)
    if isinstance(entry, bool):
        entry = {"enabled": entry}
    if not isinstance(entry, dict) or set(entry) - {"enabled", "port"}:
        raise MissionConfigError(f"{where}: mission.live_view must be true/false or {{enabled, port}}, got {entry!r}")
    enabled, port = entry.get("enabled", True), entry.get("port", 8765)
    if not isinstance(enabled, bool):
        raise MissionConfigError(f"{where}: mission.live_view.enabled must be true or false, got {enabled!r}")
    if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
        raise MissionConfigError(f"{where}: mission.live_view.port must be an integer in [0, 65535] "
                                 f"(0 = any free port), got {port!r}")
    return viz, enabled, port


@dataclass
class MissionConfig:
    name: str
    seed: int
    planner: str
    controller: str
    dt: float
    planning_period: float
    end_sim_time: float
    end_eta_target: float
    end_endurance: bool
    uavs: list[UavConfig]
    terrain: dict[str, Any]
    nodes: dict[str, dict[str, Any]] = field(default_factory=dict)
    source: str = ""
    autopilot: str = "sim"
    camera: CameraConfig = field(default_factory=CameraConfig)
    viz: bool = True              # viz_node: standard visualisation topics, recorded with the rest
    live_view: bool = False       # live_view: Foxglove WebSocket server (run_mission --live)
    live_view_port: int = 8765

    @property
    def uav_ids(self) -> list[str]:
        return [u.id for u in self.uavs]

    def end_time(self) -> float:
        """Simulated time at which the mission ends at the latest."""
        end = self.end_sim_time
        if self.end_endurance:
            end = min(end, min(presets.uav_limits(u.preset).endurance for u in self.uavs))
        return end

    def to_dict(self) -> dict[str, Any]:
        return {
            "mission": {
                "name": self.name,
                "seed": self.seed,
                "planner": self.planner,
                "controller": self.controller,
                "autopilot": self.autopilot,
                "dt": self.dt,
                "planning_period": self.planning_period,
                "end": {
                    "sim_time": self.end_sim_time,
                    "eta_target": self.end_eta_target,
                    "endurance": self.end_endurance,
                },
                "uavs": [u.__dict__.copy() for u in self.uavs],
                "camera": dict(self.camera.__dict__),
                "viz": self.viz,
                "live_view": {"enabled": self.live_view, "port": self.live_view_port},
            },
            "terrain": dict(self.terrain),
            "nodes": copy.deepcopy(self.nodes),
        }


def _require(mapping: dict, key: str, where: str) -> Any:
    if not isinstance(mapping, dict) or key not in mapping:
        raise MissionConfigError(f"{where}: missing key '{key}'")
    return mapping[key]


def _positive(value: Any, where: str) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError) as exc:
        raise MissionConfigError(f"{where}: expected a number, got {value!r}") from exc
    if not number > 0 or number != number or number == float("inf"):
        raise MissionConfigError(f"{where}: must be a positive finite number, got {value!r}")
    return number


def parse_mission(data: dict[str, Any], source: str = "") -> MissionConfig:
    """Validate a mission mapping (as loaded from YAML)."""
    where = source or "mission"
    mission = _require(data, "mission", where)
    planner = mission.get("planner", "hedac")
    if planner not in PLANNERS:
        raise MissionConfigError(f"{where}: mission.planner must be one of {PLANNERS}, got {planner!r}")
    autopilot = mission.get("autopilot", "sim")
    if autopilot not in AUTOPILOTS:
        raise MissionConfigError(
            f"{where}: mission.autopilot must be one of {AUTOPILOTS} (sim: sim_uav; mavlink: the MAVLink "
            f"vehicle simulator behind mavlink_bridge), got {autopilot!r}")
    controller = mission.get("controller", "mpc")
    if controller not in CONTROLLERS:
        raise MissionConfigError(f"{where}: mission.controller must be one of {CONTROLLERS}, got {controller!r}")
    dt = _positive(mission.get("dt", field_default(ControllerNodeConfig, "sim_step")), f"{where}: mission.dt")
    if dt > 0.1 + 1e-12:
        raise MissionConfigError(f"{where}: mission.dt = {dt} s gives setpoints below 10 Hz; use <= 0.1")
    planning_period = _positive(mission.get("planning_period", field_default(ControllerNodeConfig, "planning_period")),
                                f"{where}: mission.planning_period")
    if not _multiple_of(planning_period, dt):
        raise MissionConfigError(f"{where}: planning_period ({planning_period}) must be a multiple of dt ({dt})")
    end = mission.get("end", {}) or {}
    eta_target = float(end.get("eta_target", 1.0))
    if not 0.0 < eta_target <= 1.0:
        raise MissionConfigError(f"{where}: mission.end.eta_target must be in (0, 1], got {eta_target}")
    uav_entries = _require(mission, "uavs", f"{where}: mission")
    if not isinstance(uav_entries, list) or not uav_entries:
        raise MissionConfigError(f"{where}: mission.uavs must be a non-empty list")
    uavs: list[UavConfig] = []
    for index, entry in enumerate(uav_entries):
        item = f"{where}: mission.uavs[{index}]"
        uav_id = str(_require(entry, "id", item))
        preset = str(_require(entry, "preset", item))
        camera = str(_require(entry, "camera", item))
        if preset not in presets.uav_names():
            raise MissionConfigError(f"{item}: unknown UAV preset {preset!r}; known: {presets.uav_names()}")
        if camera not in presets.camera_names():
            raise MissionConfigError(f"{item}: unknown camera {camera!r}; known: {presets.camera_names()}")
        goal = _positive(entry.get("goal_height", field_default(ControllerNodeConfig, "goal_height")),
                         f"{item}.goal_height")
        if "min_height_above_terrain" in entry:
            raise MissionConfigError(
                f"{item}.min_height_above_terrain: the minimum height above terrain is the scenario's "
                "(min_height_above_terrain of its home feature, terrain.scenario_path), the one source every "
                "node takes from /search/area; remove it here")
        uavs.append(UavConfig(uav_id, preset, camera, goal))
    ids = [u.id for u in uavs]
    if len(set(ids)) != len(ids):
        raise MissionConfigError(f"{where}: duplicate UAV ids in {ids}")
    if autopilot == "mavlink" and len(uavs) > MAVLINK_MAX_UAVS:
        raise MissionConfigError(
            f"{where}: mission.autopilot mavlink flies at most {MAVLINK_MAX_UAVS} UAVs (one UDP port each), "
            f"got {len(uavs)}")
    camera = _camera(mission.get("camera"), where)
    if camera.images and autopilot != "sim":
        raise MissionConfigError(f"{where}: mission.camera images/detector need mission.autopilot sim "
                                 f"(sim_uav renders the images), got autopilot {autopilot!r}")
    viz, live_view, live_view_port = _live_view(mission, where)
    nodes = data.get("nodes", {}) or {}
    if not isinstance(nodes, dict):
        raise MissionConfigError(f"{where}: 'nodes' must map node names to parameter overrides")
    # the planner's epochs are the UAVs' poses, which the simulator sends at the multiples of
    # its pose_period: an epoch between two would never come (the lockstep would stall)
    pose_period = float((nodes.get("sim_uav") or {}).get("pose_period", field_default(LoopConfig, "pose_period")))
    if pose_period > 0 and not _multiple_of(planning_period, pose_period):
        raise MissionConfigError(f"{where}: planning_period ({planning_period}) must be a multiple of "
                                 f"nodes.sim_uav.pose_period ({pose_period}): the planner's epochs are poses")
    terrain = dict(data.get("terrain", {}) or {})
    h_min = _scenario(terrain, where).min_height_above_terrain
    for index, uav in enumerate(uavs):
        if uav.goal_height < h_min:
            raise MissionConfigError(f"{where}: mission.uavs[{index}].goal_height {uav.goal_height} is below the "
                                     f"scenario's minimum height above terrain {h_min}")
    return MissionConfig(
        name=str(mission.get("name", "mission")),
        seed=int(mission.get("seed", 1)),
        planner=planner,
        controller=controller,
        dt=dt,
        planning_period=planning_period,
        end_sim_time=_positive(end.get("sim_time", 1500.0), f"{where}: mission.end.sim_time"),
        end_eta_target=eta_target,
        end_endurance=bool(end.get("endurance", True)),
        uavs=uavs,
        terrain=terrain,
        nodes={str(k): dict(v or {}) for k, v in nodes.items()},
        source=source,
        autopilot=autopilot,
        camera=camera,
        viz=viz,
        live_view=live_view,
        live_view_port=live_view_port,
    )


def _scenario(terrain: dict[str, Any], where: str) -> Any:
    from terrain_server.scenario import ScenarioError, default_scenario_path, load_scenario

    path = str(terrain.get("scenario_path", "") or "") or default_scenario_path()
    try:
        return load_scenario(path)
    except ScenarioError as exc:
        raise MissionConfigError(f"{where}: terrain.scenario_path: {exc}") from exc


def scenario_min_height(config: MissionConfig) -> float:
    """The minimum height above terrain of the mission's scenario [m]: the one limit every node
    (controller, MAVLink bridge, report) takes from /search/area."""
    return float(_scenario(config.terrain, config.source).min_height_above_terrain)


def load_mission(path: Path | str) -> MissionConfig:
    path = Path(path)
    try:
        with open(path, encoding="utf-8") as handle:
            data = yaml.safe_load(handle)
    except OSError as exc:
        raise MissionConfigError(f"cannot read mission file {path}: {exc}") from exc
    except yaml.YAMLError as exc:
        raise MissionConfigError(f"{path}: not valid YAML: {exc}") from exc
    return parse_mission(data, str(path))


def default_mission_path() -> Path:
    """The built-in default mission: installed share/sar_mission/config, else the source tree."""
    try:
        from ament_index_python.packages import get_package_share_directory

        installed = Path(get_package_share_directory("sar_mission")) / "config" / "default_mission.yaml"
        if installed.exists():
            return installed
    except (ImportError, LookupError):
        pass
    return Path(__file__).resolve().parent.parent / "config" / "default_mission.yaml"


def planner_executable(config: MissionConfig) -> tuple[str, str]:
    return ("hedac_planner", "hedac_planner") if config.planner == "hedac" else ("hedac_planner", "lawnmower_planner")


def controller_executable(config: MissionConfig) -> tuple[str, str]:
    return ("mpc_controller", "mpc_controller") if config.controller == "mpc" else ("mpc_controller", "simple_controller")


class ProcessSpec(NamedTuple):
    """One process of the mission's graph."""

    name: str          # process name: key of node_parameters and of the mission's nodes:
    package: str
    executable: str
    config_file: str   # <package>/config/<config_file>.yaml holds its defaults
    namespace: str     # "" or "/<uav id>"


def node_arguments(params_file: str, namespace: str) -> list[str]:
    """A node's own ``--ros-args`` (parameter file, namespace): on its process's command line,
    or handed to its class by the component container."""
    args = ["--ros-args", "--params-file", params_file]
    if namespace:
        args += ["-r", f"__ns:={namespace}"]
    return args


def process_specs(config: MissionConfig) -> list[ProcessSpec]:
    """The node processes of the mission, recorder first and simulator last (start order)."""
    planner_pkg, planner_exe = planner_executable(config)
    controller_pkg, controller_exe = controller_executable(config)
    specs = [
        ProcessSpec("mcap_recorder", "mission_recorder", "mcap_recorder", "mcap_recorder", ""),
        ProcessSpec("terrain_server", "terrain_server", "terrain_server", "terrain_server", ""),
        ProcessSpec("coverage_node", "coverage_tracker", "coverage_node", "coverage_node", ""),
        ProcessSpec("planner", planner_pkg, planner_exe, planner_exe, ""),
    ]
    for uav in config.uavs:
        specs.append(ProcessSpec(f"controller_{uav.id}", controller_pkg, controller_exe, controller_exe, "/" + uav.id))
    if config.camera.detector:  # YOLO on the sim's images, each image once it answered the last
        for uav in config.uavs:
            specs.append(ProcessSpec(f"detector_{uav.id}", "yolo_detector", "yolo_detector", "yolo_detector",
                                     "/" + uav.id))
    if config.viz:  # standard visualisation topics (OccupancyGrid, MarkerArray, NavSatFix)
        specs.append(ProcessSpec("viz_node", "sar_live_view", "viz_node", "viz_node", ""))
    if config.live_view:  # Foxglove WebSocket server
        specs.append(ProcessSpec("live_view", "sar_live_view", "live_view", "live_view", ""))
    if config.autopilot == "mavlink":
        for uav in config.uavs:
            specs.append(ProcessSpec(f"bridge_{uav.id}", "mavlink_bridge", "mavlink_bridge", "mavlink_bridge",
                                     "/" + uav.id))
    else:
        specs.append(ProcessSpec("sim_uav", "sim_uav", "sim_uav", "sim_uav", ""))
    return specs


# Where the mission's processes run (``run_mission --role``): ``all`` on one host; split,
# the ground station runs what needs the whole search (terrain, coverage, planner,
# recording) and each aircraft's companion computer its own vehicle interface, controller
# and detector. The simulated vehicles (sim_uav, one process for every UAV and the owner of
# /clock) stand for the aircraft's autopilots: they run on the onboard host of the
# mission's first UAV, so that /clock stays one clock; with the MAVLink autopilot each
# aircraft's host runs its own bridge.
ROLES = ("all", "ground", "onboard")
GROUND_PROCESSES = ("mcap_recorder", "terrain_server", "coverage_node", "planner", "viz_node", "live_view")
# An aircraft's own flight log (mcap_recorder under this node name): its setpoints, odometry
# and controller status, recorded on board, so a link cut leaves no hole in what it did.
ONBOARD_RECORDER = "onboard_recorder"


def _onboard_uav(process: str, config: MissionConfig) -> str | None:
    """The UAV id an onboard process belongs to (controller_/detector_/bridge_<id>), else None."""
    for prefix in ("controller_", "detector_", "bridge_"):
        if process.startswith(prefix) and process[len(prefix):] in config.uav_ids:
            return process[len(prefix):]
    return None


def role_process_specs(config: MissionConfig, role: str, uavs: list[str] | None = None) -> list[ProcessSpec]:
    """The processes of :func:`process_specs` that run on a host of ``role``, in start order.
    ``uavs`` (onboard only): the aircraft this host carries; sim_uav goes with the first UAV."""
    if role not in ROLES:
        raise MissionConfigError(f"role must be one of {ROLES}, got {role!r}")
    specs = process_specs(config)
    if role == "all":
        if uavs:
            raise MissionConfigError("--uav names an aircraft's host: use it with --role onboard")
        return specs
    if role == "ground":
        if uavs:
            raise MissionConfigError("--uav names an aircraft's host: the ground role runs no aircraft")
        return [s for s in specs if s.name in GROUND_PROCESSES]
    if not uavs:
        raise MissionConfigError(f"--role onboard needs --uav ID (one of {config.uav_ids})")
    unknown = [u for u in uavs if u not in config.uav_ids]
    if unknown or len(set(uavs)) != len(uavs):
        raise MissionConfigError(f"--uav {uavs}: each must be one of the mission's UAVs {config.uav_ids}, once")
    mine = [ProcessSpec(ONBOARD_RECORDER, "mission_recorder", "mcap_recorder", "mcap_recorder", "")]
    for spec in specs:
        if _onboard_uav(spec.name, config) in uavs:
            mine.append(spec)
        elif spec.name == "sim_uav" and config.uav_ids[0] in uavs:
            mine.append(spec)
    return mine


SPLIT_STARTUP_TIMEOUT_S = 300.0  # [wall s] the simulator waits this long for the other hosts' nodes
LINK_LOSS_TIMEOUT_S = 3.0        # [wall s] of silence from the ground before an aircraft acts on its own


def split_role_parameters(config: MissionConfig, implied: dict[str, dict[str, Any]],
                          uavs: list[str] | None = None) -> None:
    """What the hosts of split roles add to :func:`node_parameters`: the simulator waits
    longer for the other hosts at the start (they start independently) and goes on without
    the ground's acknowledgements while it is unreachable; the controllers' link-loss
    behaviour is on (mpc_controller.link_loss)."""
    if "sim_uav" in implied:
        implied["sim_uav"]["startup_timeout"] = SPLIT_STARTUP_TIMEOUT_S
        implied["sim_uav"]["ground_link_timeout"] = LINK_LOSS_TIMEOUT_S
    for uav in config.uavs:
        implied[f"controller_{uav.id}"]["link_loss_timeout"] = LINK_LOSS_TIMEOUT_S
    # Raw images never cross the link: the detector runs on board and sends detections; the
    # ground's recorder leaves the images out (a subscriber there would pull them across).
    no_images = ["/parameter_events"] + [
        f"/{u.id}/{topic}" for u in config.uavs for topic in (names.CAMERA_IMAGE, names.DETECTIONS_IMAGE)]
    for ground_reader in ("mcap_recorder", "live_view"):  # they subscribe to every topic
        if ground_reader in implied:
            implied[ground_reader]["topics_exclude"] = list(no_images)
    if uavs:  # an onboard host: its flight log (the latched terrain and area once, to check it against)
        log = dict(implied["mcap_recorder"])
        log["output"] = str(Path(log["output"]).with_name("onboard.mcap"))
        # /clock too: the recorder's time source (log_time_from recorded_clock)
        log["topics_include"] = [names.CLOCK, "/terrain/elevation", "/search/area", "/mission/events"] + [
            f"/{u}/{t}" for u in uavs for t in ("setpoint/velocity", "odom", "controller/status")]
        implied[ONBOARD_RECORDER] = log


def node_parameters(
    config: MissionConfig, run_dir: Path, run_id: str, domain_id: int = 0
) -> dict[str, dict[str, Any]]:
    """Parameters the mission implies, per process name (before package defaults are merged)."""
    ids = config.uav_ids
    uav_presets = [u.preset for u in config.uavs]
    cameras = [u.camera for u in config.uavs]
    terrain = config.terrain
    params: dict[str, dict[str, Any]] = {
        "terrain_server": {
            "dem_path": str(terrain.get("dem_path", "")),
            "scenario_path": str(terrain.get("scenario_path", "")),
            "resolution": float(terrain.get("resolution", 5.0)),
            "seed": int(terrain.get("seed", config.seed)),
        },
        # Nodes that stamp every output with its input's stamp read no clock: without
        # use_sim_time they do not take the /clock of every step (docs/ARCHITECTURE.md,
        # "Executors and the cost of a step"); the recorder stamps with the /clock it records.
        "coverage_node": {
            "use_sim_time": False,
            "uav_ids": ids,
            "run_id": run_id,
            "checkpoint_path": str(run_dir / "coverage_checkpoint.npz"),
        },
        "planner": {
            "use_sim_time": False,  # lockstep: its epochs are pose stamps
            "uav_ids": ids,
            "uav_presets": uav_presets,
            "camera_presets": cameras,
            "planning_period": config.planning_period,
            "goal_heights": [float(u.goal_height) for u in config.uavs],  # the lawnmower's line spacing
        },
        "sim_uav": {
            "uav_ids": ids,
            "uav_presets": uav_presets,
            "camera_presets": cameras,
            "dt": config.dt,
            "seed": config.seed,
            "lockstep": True,
            "wait_for_recorder": "mcap_recorder",
            # the lockstep's readers of step 0: the controllers (odometry) and the planner (pose)
            "wait_for_odometry_readers": controller_executable(config)[1],
            "wait_for_pose_readers": planner_executable(config)[1],
            "max_sim_time": config.end_time() + 1.0,
        },
        "mcap_recorder": {
            "use_sim_time": False,  # simulated time all the same: from the /clock it records
            "log_time_from": "recorded_clock",
            "output": str(run_dir / "mission.mcap"),
        },
        "viz_node": {"use_sim_time": False, "uav_ids": ids},  # stamped by its inputs
        "live_view": {"use_sim_time": True, "port": config.live_view_port},
    }
    for uav in config.uavs:
        params[f"controller_{uav.id}"] = {
            "use_sim_time": False,
            "uav_id": uav.id,
            "uav_preset": uav.preset,
            "goal_height": uav.goal_height,
            "planning_period": config.planning_period,
        }
    sensing = sensing_model(config)
    params["coverage_node"]["recall_table"] = sensing["recall_table"]
    # MCAP metadata values are strings: one record, each value JSON
    params["mcap_recorder"]["metadata"] = json.dumps(
        {"sensing_model": {k: v if isinstance(v, str) else json.dumps(v) for k, v in sensing.items()}})
    if "sim_uav" in params:
        _camera_parameters(config, params)
    if config.autopilot == "mavlink":
        _mavlink_parameters(config, params, domain_id)
    return params


def _resolved(config: MissionConfig, process: str, package: str, node_file: str, key: str) -> Any:
    """One parameter as the process will start with it: the mission's ``nodes:`` entry, else
    the package default (for parameters the mission itself does not imply)."""
    entry = config.nodes.get(process, {})
    return entry[key] if key in entry else package_defaults(package, node_file).get(key)


def sim_end_wait_s(config: MissionConfig) -> float:
    """How long the simulator may wait at the end for the ground's acknowledgements [wall s]
    (sim_uav ``ground_link_end_wait``; on when the ground is on another host)."""
    return float(_resolved(config, "sim_uav", "sim_uav", "sim_uav", "ground_link_end_wait") or 0.0)


def recall_table_for(config: MissionConfig) -> tuple[Path, str]:
    """The recall table the coverage model must use, and why (one rule: the recall of the
    detector that produces the detections).

    - ``nodes.coverage_node.recall_table`` set: that file (the user vouches for it);
    - no detector in the loop: the simulation models the paper's detector, Table 1;
    - the detector in the loop: the table measured for its model -- the shipped model's
      ``recall_measured_yolov8n.csv``, any other model's ``<model>.recall.csv`` beside it
      (what ``evaluate_detector --model M`` writes by default). A model without a table is
      an error: its recall is unknown, so eta would be made up.
    """
    from coverage_tracker.recall import measured_table_path, model_table_path, paper_table_path

    override = config.nodes.get("coverage_node", {}).get("recall_table")
    if override:
        return Path(str(override)), "nodes.coverage_node.recall_table"
    if not config.camera.detector:
        return paper_table_path(), "no detector in the loop: the paper's detector (Table 1)"
    models = {str(_resolved(config, f"detector_{u.id}", "yolo_detector", "yolo_detector", "model_path") or "")
              for u in config.uavs}
    if len(models) > 1:
        raise MissionConfigError(f"{config.source or 'mission'}: the detectors run different models {sorted(models)}; "
                                 "one coverage model needs one recall table (set nodes.coverage_node.recall_table)")
    model = models.pop()
    table = model_table_path(model) if model else None
    if not model or (Path(model).stem == "person_yolov8n" and not table.is_file()):
        return measured_table_path(), "detector in the loop: measured on the shipped person_yolov8n"
    if not table.is_file():
        raise MissionConfigError(
            f"{config.source or 'mission'}: no recall table for the detector model {model}: expected {table} "
            f"(evaluate_detector --model {model} ... writes it) or nodes.coverage_node.recall_table")
    return table, f"detector in the loop: measured for {model}"


def detector_recall_settings(config: MissionConfig) -> dict[str, dict[str, Any]]:
    """Per UAV, the detector parameters the recall depends on as its node will start with them
    (``coverage_tracker.recall.RECALL_DETECTOR_SETTINGS``); empty without a detector in the loop."""
    from coverage_tracker.recall import RECALL_DETECTOR_SETTINGS

    if not config.camera.detector:
        return {}
    return {u.id: {name: _resolved(config, f"detector_{u.id}", "yolo_detector", "yolo_detector", name)
                   for name in RECALL_DETECTOR_SETTINGS}
            for u in config.uavs}


def mission_gsd_range(config: MissionConfig) -> dict[str, tuple[float, float]]:
    """Nadir GSD [cm/px] per UAV at the scenario's minimum and its goal height above the terrain, at the
    resolution the coverage model is told (the rendered one when images are rendered)."""
    from coverage_tracker.sensing import gsd_cm
    from sim_uav.camera_render import scaled_spec

    out = {}
    h_min = scenario_min_height(config)
    for uav in config.uavs:
        spec = presets.camera_spec(uav.camera)
        if config.camera.images:
            spec = scaled_spec(spec, config.camera.downscale)
        out[uav.id] = (float(gsd_cm(spec, h_min)), float(gsd_cm(spec, uav.goal_height)))
    return out


def sensing_model(config: MissionConfig) -> dict[str, Any]:
    """What the coverage model assumes in this mission (recorded in the MCAP metadata
    ``sensing_model`` and summary.json); a table that does not reach the GSD of the goal
    height is a :class:`MissionConfigError` (eta would silently stay 0 there)."""
    from coverage_tracker.recall import RecallTable, RecallTableError, file_sha256

    path, reason = recall_table_for(config)
    try:
        table = RecallTable.load(path)
    except (RecallTableError, FileNotFoundError) as exc:
        raise MissionConfigError(f"{config.source or 'mission'}: recall table: {exc}") from None
    detectors = detector_recall_settings(config)
    for uav_id, settings in detectors.items():
        mismatches = table.setting_mismatches(settings)
        if mismatches:
            raise MissionConfigError(
                f"{config.source or 'mission'}: detector_{uav_id} flies {', '.join(mismatches)}: the recall "
                f"table {path} was measured at other settings, so eta would not be this detector's. Fly the "
                "table's settings, or measure a table at these (evaluate_detector, yolo_detector README)")
    gsd = mission_gsd_range(config)
    for uav_id, (_, at_goal) in gsd.items():
        if at_goal > table.max_gsd_cm:
            raise MissionConfigError(
                f"{config.source or 'mission'}: {uav_id}'s nadir GSD at its goal height is {at_goal:.2f} cm/px, beyond "
                f"the recall table {path} (up to {table.max_gsd_cm:g} cm/px): the coverage model would credit no "
                "image. Lower mission.camera.downscale or the goal height, or use a table measured that far")
    sim_interval = _resolved(config, "sim_uav", "sim_uav", "sim_uav", "capture_interval") or [0.0]
    intervals = {}
    for i, uav in enumerate(config.uavs):
        value = float(sim_interval[i] if len(sim_interval) > 1 else sim_interval[0])
        intervals[uav.id] = value if value > 0 else presets.camera_spec(uav.camera).capture_interval
    return {
        "recall_table": str(path),
        "recall_table_sha256": file_sha256(path),
        "recall_table_reason": reason,
        "recall_table_gsd_cm": [table.min_gsd_cm, table.max_gsd_cm],
        "coverage_model": str(_resolved(config, "coverage_node", "coverage_tracker", "coverage_node",
                                        "coverage_model") or "independent_looks"),
        "detector_in_loop": config.camera.detector,
        "recall_table_measured_with": table.measured_with or None,
        "detector_settings": detectors or None,
        "nadir_gsd_cm_min_goal": {u: list(v) for u, v in gsd.items()},
        "capture_interval_s": intervals,
    }


def _camera_parameters(config: MissionConfig, params: dict[str, dict[str, Any]]) -> None:
    """People seeded by the mission; images and one detector per UAV as mission.camera says."""
    sim = params["sim_uav"]
    sim["people_seed"] = config.seed
    if not config.camera.images:
        return
    sim["publish_images"] = True
    sim["image_downscale"] = float(config.camera.downscale)
    if config.camera.detector:
        # The first images must not go out before the detectors (slow to load) listen, and
        # each only once its detector answered the last: a detector in wall time beside a
        # simulation faster than real time would otherwise drop images as the machine's
        # speed decides (its queue keeps the newest).
        sim["wait_for_image_subscriber"] = "yolo_detector"
        sim["wait_for_detections"] = True
        for uav in config.uavs:
            params[f"detector_{uav.id}"] = {
                "use_sim_time": True,
                "uav_id": uav.id,
                "publish_debug_image": False,  # the recorder subscribes to everything
            }


def mavlink_port(domain_id: int, index: int) -> int:
    """UDP port of UAV ``index``'s MAVLink link in the run on ROS domain ``domain_id``:
    distinct per UAV and per domain id (domains 30 apart share ports; runs on the same
    domain never overlap anyway)."""
    if not 0 <= index < MAVLINK_MAX_UAVS:
        raise MissionConfigError(f"the mavlink autopilot supports at most {MAVLINK_MAX_UAVS} UAVs per run")
    return MAVLINK_PORT_BASE + (MAVLINK_MAX_UAVS * int(domain_id)) % MAVLINK_PORT_SPAN + index


def _mavlink_parameters(config: MissionConfig, params: dict[str, dict[str, Any]], domain_id: int) -> None:
    """Wall time for everyone, free-running planner and controllers, a bridge per UAV."""
    params.pop("sim_uav", None)
    for entry in params.values():
        entry["use_sim_time"] = False
    params["mcap_recorder"]["log_time_from"] = "node_clock"  # no /clock: system time
    params["planner"]["lockstep"] = False
    for index, uav in enumerate(config.uavs):
        params[f"controller_{uav.id}"]["lockstep"] = False
        params[f"bridge_{uav.id}"] = {
            "use_sim_time": False,
            "uav_id": uav.id,
            "uav_preset": uav.preset,
            "camera_preset": uav.camera,
            "connection_url": f"udpout:127.0.0.1:{mavlink_port(domain_id, index)}",
        }


def merge_overrides(base: dict[str, Any], overrides: dict[str, Any]) -> dict[str, Any]:
    merged = dict(base)
    merged.update(overrides)
    return merged


def process_parameters(config: MissionConfig, implied: dict[str, dict[str, Any]], process: str) -> dict[str, Any]:
    """One process's parameters above its package defaults: what the mission implies
    (:func:`node_parameters`), then the mission's own ``nodes:`` entry for it."""
    return merge_overrides(implied.get(process, {}), config.nodes.get(process, {}))


def package_defaults(package: str, node_file: str) -> dict[str, Any]:
    """ros__parameters (first node entry) of ``<package>/config/<node_file>.yaml``: the
    installed share dir, else the source tree (this file's ``src/`` siblings)."""
    candidates = []
    try:
        from ament_index_python.packages import get_package_share_directory

        candidates.append(Path(get_package_share_directory(package)) / "config" / f"{node_file}.yaml")
    except (ImportError, LookupError):
        pass
    candidates.append(Path(__file__).resolve().parents[2] / package / "config" / f"{node_file}.yaml")
    path = next((c for c in candidates if c.exists()), None)
    if path is None:
        return {}
    with open(path, encoding="utf-8") as handle:
        data = yaml.safe_load(handle) or {}
    for entry in data.values():
        if isinstance(entry, dict) and "ros__parameters" in entry:
            return dict(entry["ros__parameters"])
    return {}


def resolved_parameters(config: MissionConfig, implied: dict[str, dict[str, Any]], process: str,
                        package: str, node_file: str) -> dict[str, Any]:
    """Every parameter a process starts with: package defaults < implied < ``nodes:``."""
    params = package_defaults(package, node_file)
    params.update(process_parameters(config, implied, process))
    return params
