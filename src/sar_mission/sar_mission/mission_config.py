"""Mission configuration: the mission YAML, validated, and the per-node parameters it implies.

The mission YAML (``config/default_mission.yaml``) says what to fly; each node's own
defaults live in its package's ``config/<node>.yaml``. :func:`node_parameters` merges the
two (package defaults < values the mission implies < the mission's ``nodes:`` overrides)
so that the harness and the launch file start the same graph.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from sar_common import presets

PLANNERS = ("hedac", "lawnmower")
CONTROLLERS = ("mpc", "simple")


class MissionConfigError(ValueError):
    """The mission YAML cannot be flown; the message names the offending key."""


@dataclass(frozen=True)
class UavConfig:
    id: str
    preset: str
    camera: str
    goal_height: float
    min_height_above_terrain: float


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
                "dt": self.dt,
                "planning_period": self.planning_period,
                "end": {
                    "sim_time": self.end_sim_time,
                    "eta_target": self.end_eta_target,
                    "endurance": self.end_endurance,
                },
                "uavs": [u.__dict__.copy() for u in self.uavs],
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
    controller = mission.get("controller", "mpc")
    if controller not in CONTROLLERS:
        raise MissionConfigError(f"{where}: mission.controller must be one of {CONTROLLERS}, got {controller!r}")
    dt = _positive(mission.get("dt", 0.1), f"{where}: mission.dt")
    if dt > 0.1 + 1e-12:
        raise MissionConfigError(f"{where}: mission.dt = {dt} s gives setpoints below 10 Hz; use <= 0.1")
    planning_period = _positive(mission.get("planning_period", 1.0), f"{where}: mission.planning_period")
    ratio = planning_period / dt
    if abs(ratio - round(ratio)) > 1e-6:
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
        goal = _positive(entry.get("goal_height", 55.0), f"{item}.goal_height")
        h_min = _positive(entry.get("min_height_above_terrain", 35.0), f"{item}.min_height_above_terrain")
        if goal < h_min:
            raise MissionConfigError(f"{item}: goal_height {goal} is below min_height_above_terrain {h_min}")
        uavs.append(UavConfig(uav_id, preset, camera, goal, h_min))
    ids = [u.id for u in uavs]
    if len(set(ids)) != len(ids):
        raise MissionConfigError(f"{where}: duplicate UAV ids in {ids}")
    nodes = data.get("nodes", {}) or {}
    if not isinstance(nodes, dict):
        raise MissionConfigError(f"{where}: 'nodes' must map node names to parameter overrides")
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
        terrain=dict(data.get("terrain", {}) or {}),
        nodes={str(k): dict(v or {}) for k, v in nodes.items()},
        source=source,
    )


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


def node_parameters(config: MissionConfig, run_dir: Path, run_id: str) -> dict[str, dict[str, Any]]:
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
        "coverage_node": {
            "use_sim_time": True,
            "uav_ids": ids,
            "run_id": run_id,
            "checkpoint_path": str(run_dir / "coverage_checkpoint.npz"),
        },
        "planner": {
            "use_sim_time": True,
            "uav_ids": ids,
            "uav_presets": uav_presets,
            "camera_presets": cameras,
            "planning_period": config.planning_period,
            "goal_height": float(config.uavs[0].goal_height),
        },
        "sim_uav": {
            "uav_ids": ids,
            "uav_presets": uav_presets,
            "camera_presets": cameras,
            "dt": config.dt,
            "seed": config.seed,
            "lockstep": True,
            "max_sim_time": config.end_time() + 1.0,
        },
        "mcap_recorder": {
            "use_sim_time": True,
            "output": str(run_dir / "mission.mcap"),
        },
    }
    for uav in config.uavs:
        params[f"controller_{uav.id}"] = {
            "use_sim_time": True,
            "uav_id": uav.id,
            "uav_preset": uav.preset,
            "goal_height": uav.goal_height,
            "min_height_above_terrain": uav.min_height_above_terrain,
            "planning_period": config.planning_period,
        }
    return params


def merge_overrides(base: dict[str, Any], overrides: dict[str, Any]) -> dict[str, Any]:
    merged = dict(base)
    merged.update(overrides)
    return merged
