"""The mission's cores in one process, without DDS: the loop's own speed limit.

:func:`run_core_loop` flies the mission the node graph flies (sim_uav in lockstep with
the coverage node, the HEDAC or the lawnmower planner and one controller per UAV) with the
same pure modules the nodes call, the same parameters (package defaults < what the mission implies
< the mission's ``nodes:``, :func:`sar_mission.mission_config.resolved_parameters`), in
the graph's lockstep order. Per sim step ``t_k``:

1. every vehicle advances to ``t_k`` with its held setpoint (sim_uav's own world,
   :class:`sim_uav.world.SimWorld`);
2. the captures due in ``(t_{k-1}, t_k]`` update the coverage (the sim waits for each
   acknowledgement before it publishes the state);
3. the state at ``t_k``; at a multiple of the simulator's ``pose_period`` (the pose) the
   coverage adds the distance flown and, at an epoch (``t_k = j * planning_period``), the
   planner plans from the states at ``t_k`` and the m that includes every capture up to ``t_k``;
4. each controller answers the state at ``t_k`` with the route of that epoch.

What the graph's messages do to the values is done here too, so that the loop computes
what the nodes compute: rasters and polygons travel as float32, yaw as a quaternion,
the odometry's velocity in the body frame, time as (sec, nanosec) stamps.

No rclpy import (tests/mission/test_core_loop.py checks it): the figures it prints are
the cores' cost alone, what the DDS graph's real-time factor is measured against.
"""
from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
import shapely
from shapely.geometry import Point, Polygon

from coverage_tracker.coverage import CoverageState
from coverage_tracker.recall import RecallTable
from coverage_tracker.node_config import CoverageNodeConfig
from coverage_tracker.sensing import camera_spec_from
from coverage_tracker.tracker import CaptureIn, CoverageTracker
from hedac_planner.epochs import EpochGate
from hedac_planner.lawnmower import LawnmowerSurvey, line_spacing, parse_line_angle, per_uav, search_polygon
from hedac_planner.potential import HedacPotential
from mpc_controller.controller import MpcTrackingController, RouteController, TrackingSettings
from mpc_controller.controller import VehicleState as ControllerState
from mpc_controller.mpc import MpcConfig
from mpc_controller.route_tracking import Route, Terrain
from mpc_controller.simple_controller import SimpleConfig, SimpleController
from sar_common import presets
from sar_common.geodesy import GeoAnchor
from sar_common.grid import GridSpec
from sar_common.names import MAP_FRAME
from sar_common.parameters import build
from sar_common.safety import limits_from_search_area
from sar_mission.mission_config import MissionConfig, node_parameters, process_specs, resolved_parameters
from sar_common import frames
from sim_uav.kinematics import VehicleState
from sim_uav.loop import pose_due, pose_period_ns
from sim_uav.world import Capture, SimWorld
from terrain_server.terrain import SearchWorld, build_search_world

NS = 1_000_000_000
COMPONENTS = ("sim", "coverage", "planner", "controller")

_LOG = logging.getLogger(__name__)  # the coverage tracker's lines, as the node would log them


@dataclass
class CoreLoopResult:
    sim_time: float                      # [s] simulated
    steps: int
    eta: float                           # after the last capture
    eta_samples: list[tuple[float, float]]  # (capture time [s], eta after it)
    images: int
    distance_flown: dict[str, float]     # [m] horizontal, per UAV (as the coverage node counts it)
    min_height_above_terrain: dict[str, float]  # [m] lowest, from the first time at the minimum on
    max_altitude: dict[str, float]       # [m] highest map z
    max_outside_flight_area: dict[str, float]  # [m] farthest outside the flight area (0: never left it)
    limits: dict[str, float]             # the scenario's min_height_above_terrain and max_altitude [m]
    wall_time: float                     # [s] the loop, set-up excluded
    setup_time: float                    # [s] terrain, prior, solvers
    component_time: dict[str, float] = field(default_factory=dict)  # [wall s] per COMPONENTS

    @property
    def real_time_factor(self) -> float:
        return self.sim_time / self.wall_time if self.wall_time > 0 else math.inf


# --- what the messages do to the values -----------------------------------------------
def _as_float32(values: np.ndarray) -> np.ndarray:
    """A raster as a RasterField carries it (float32)."""
    return np.ascontiguousarray(values, dtype=np.float32)


def _polygon_as_received(vertices: np.ndarray) -> np.ndarray:
    """An ENU polygon as geometry_msgs/Polygon carries it (Point32: float32)."""
    return np.asarray(vertices, dtype=float)[:, :2].astype(np.float32).astype(float)


def _yaw_as_received(yaw: float) -> float:
    """A yaw sent as the quaternion (0, 0, sin(yaw/2), cos(yaw/2)), read back as the nodes do."""
    return frames.yaw_from_quaternion(*frames.yaw_quaternion(yaw))


def _stamp_seconds(ns: int) -> float:
    """Seconds of the stamp (sec, nanosec) of ``ns``, as time_to_seconds reads it."""
    return ns // NS + (ns % NS) * 1e-9


# --- the cores, each with its node's parameters ---------------------------------------
def mission_parameters(config: MissionConfig) -> dict[str, dict[str, Any]]:
    """Every process's parameters, resolved as the harness resolves them (no files written)."""
    implied = node_parameters(config, Path("/nonexistent-core-loop"), run_id=f"{config.name}-core-loop")
    return {s.name: resolved_parameters(config, implied, s.name, s.package, s.config_file)
            for s in process_specs(config)}


def _search_world(params: dict[str, Any]) -> SearchWorld:
    return build_search_world(
        params["scenario_path"], params["dem_path"], float(params["resolution"]), int(params["seed"]),
        margin=float(params["margin"]), relief=float(params["builtin_relief"]),
        max_missing_fraction=float(params["max_missing_fraction"]))


def search_world(config: MissionConfig) -> SearchWorld:
    """The terrain, prior and scenario the mission's terrain_server serves."""
    return _search_world(mission_parameters(config)["terrain_server"])


@dataclass
class CoreCapture:
    """One capture as the coverage node receives it (camera pose in map, optical frame)."""

    uav_id: str
    t: float                 # [s]
    position: np.ndarray     # (3,) ENU
    orientation: np.ndarray  # (4,) quaternion (x, y, z, w) of the optical frame
    camera: presets.CameraSpec


CaptureCallback = Callable[[CoreCapture], None]


def _sim_world(params: dict[str, Any], grid: GridSpec, elevation: np.ndarray) -> SimWorld:
    """sim_uav's world (:class:`sim_uav.world.SimWorld`) on the terrain, its vehicles at the start."""
    for name, wanted in (("lockstep", True), ("wait_for_coverage_ack", True), ("odometry_noise_std", 0.0),
                         ("publish_images", False)):
        if params[name] != wanted:
            raise ValueError(f"core loop: sim_uav parameter {name} = {params[name]!r} is not supported "
                             f"(only {wanted!r})")
    world = SimWorld.from_parameters(params)
    world.set_terrain(grid, elevation)
    world.start()
    return world


class _Coverage:
    """coverage_node: its own CoverageTracker (the node's accounting, sequence checks and
    per-UAV figures), fed the captures as the node reads them off camera/capture."""

    def __init__(self, params: dict[str, Any], grid: GridSpec, elevation32: np.ndarray, prior32: np.ndarray,
                 anchor: GeoAnchor) -> None:
        config = build(CoverageNodeConfig, {**params, "checkpoint_path": ""})  # one run, nothing to resume
        self.tracker = CoverageTracker(config, RecallTable.load(config.recall_table or None), config.run_id, _LOG)
        self.tracker.offer_terrain(grid, elevation32)
        if not self.tracker.offer_prior(grid, prior32, anchor, 0):
            raise ValueError("core loop: the coverage tracker did not start on the scenario's terrain and prior")
        self.state: CoverageState = self.tracker.state

    def capture(self, c: Capture, on_capture: CaptureCallback | None = None) -> float:
        """Account one image; eta after it. ``on_capture`` sees the capture as the node does."""
        v, s = c.vehicle, c.state
        camera = camera_spec_from(v.camera.horizontal_fov, v.camera.vertical_fov, v.camera.image_width,
                                  v.camera.image_height, v.camera.name)
        position = (s.x, s.y, s.z)
        stamp = _stamp_seconds(c.t_ns)
        if on_capture is not None:
            on_capture(CoreCapture(v.uav_id, stamp, np.array(position, dtype=float),
                                   np.array(c.orientation, dtype=float), camera))
        self.tracker.process_capture(CaptureIn(
            v.uav_id, v.uav_id, c.sequence, stamp, MAP_FRAME, position, tuple(c.orientation),
            camera.horizontal_fov, camera.vertical_fov, camera.image_width, camera.image_height, camera.name))
        return self.state.eta()

    def undetected(self) -> np.ndarray:
        """m as /search/undetected carries it: float32, NaN outside the domain."""
        return _as_float32(np.where(self.state.domain, self.state.undetected(), np.nan))


class _Planner:
    """hedac_planner: u from m at each epoch, per UAV heading and route."""

    def __init__(self, params: dict[str, Any], world: SearchWorld) -> None:
        if not params["lockstep"]:
            raise ValueError("core loop: the planner must run in lockstep")
        self.ids = list(params["uav_ids"])
        self.limits = {u: presets.uav_limits(p) for u, p in zip(self.ids, params["uav_presets"])}
        self.gate: EpochGate[tuple[float, float, float]] = EpochGate(self.ids, float(params["planning_period"]))
        self.route_step = float(params["route_step"])
        self.route_steps = int(math.ceil(float(params["route_horizon"]) / self.route_step - 1e-9))
        self.potential = HedacPotential(float(params["alpha"]), float(params["beta"]),
                                        float(params["planning_resolution"]), str(params["solver_method"]))
        s = world.scenario
        self.potential.set_area(search_polygon(_polygon_as_received(s.flight_area),
                                               [_polygon_as_received(z) for z in s.no_fly_zones]))
        self._solved_images = -1

    def offer(self, uav_id: str, t: float, x: float, y: float, yaw: float) -> int | None:
        return self.gate.offer(uav_id, t, (x, y, yaw))

    def plan(self, grid: GridSpec, coverage: _Coverage) -> dict[str, Route]:
        """Routes of the epoch just completed, as the controllers read them."""
        images = coverage.state.counters.images_total
        if images != self._solved_images:  # u changes only with m, i.e. with a new image
            self.potential.update(grid, coverage.undetected())
            self._solved_images = images
        references = self.potential.references(dict(self.gate.states), self.limits, self.route_step,
                                               self.route_steps)
        return {u: Route(np.ascontiguousarray(r.route[:, :2], dtype=float),
                         np.array([_yaw_as_received(float(h)) for h in r.route[:, 2]]))
                for u, r in references.items()}


class _Lawnmower:
    """lawnmower_planner: the survey laid out from /search/area, per UAV the route ahead."""

    def __init__(self, params: dict[str, Any], world: SearchWorld) -> None:
        if not params["lockstep"]:
            raise ValueError("core loop: the planner must run in lockstep")
        self.ids = list(params["uav_ids"])
        n = len(self.ids)
        limits = [presets.uav_limits(p) for p in params["uav_presets"]]
        cameras = per_uav("camera_presets", list(params["camera_presets"]), n)
        heights = per_uav("goal_heights", [float(h) for h in params["goal_heights"]], n)
        spacings = [line_spacing(presets.camera_spec(c), h, float(params["side_overlap"]))
                    for c, h in zip(cameras, heights)]
        self.gate: EpochGate[tuple[float, float, float]] = EpochGate(self.ids, float(params["planning_period"]))
        self.route_step = float(params["route_step"])
        self.route_horizon = float(params["route_horizon"])
        self.planning_period = float(params["planning_period"])
        s = world.scenario
        self.survey = LawnmowerSurvey(
            self.ids, spacings, [lim.horizontal_speed_max for lim in limits], _polygon_as_received(s.flight_area),
            [_polygon_as_received(z) for z in s.no_fly_zones], [_polygon_as_received(z.polygon) for z in s.zones],
            float(params["geofence_margin"]), parse_line_angle(params["line_angle"]), bool(params["repeat_pattern"]),
            float(params["reach_factor"]), float(params["reach_slack"]), clearance=float(params["fence_clearance"]))
        self.warnings: list[str] = []

    def offer(self, uav_id: str, t: float, x: float, y: float, yaw: float) -> int | None:
        return self.gate.offer(uav_id, t, (x, y, yaw))

    def plan(self, grid: GridSpec, coverage: _Coverage) -> dict[str, Route]:
        epoch = self.gate.unplanned()
        self.gate.mark_planned(epoch)
        routes, warnings = self.survey.routes(self.gate.time_of(epoch),
                                              {u: (x, y) for u, (x, y, _) in self.gate.states.items()},
                                              self.route_horizon, self.route_step, self.planning_period)
        self.warnings.extend(warnings)
        return {u: Route(np.ascontiguousarray(r[:, :2], dtype=float),
                         np.array([_yaw_as_received(float(h)) for h in r[:, 2]]))
                for u, r in routes.items()}


def _fields(cls: type, params: dict[str, Any], **special: Any) -> Any:
    """A config dataclass from the node parameters named like its fields, plus ``special``."""
    names = set(cls.__dataclass_fields__)
    return cls(**{k: params[k] for k in names if k in params and k not in special}, **special)


class _Controller:
    """mpc_controller / simple_controller of one UAV, answering the odometry at every step."""

    def __init__(self, params: dict[str, Any], kind: str, world: SearchWorld, grid: GridSpec,
                 elevation32: np.ndarray) -> None:
        if not params["lockstep"]:
            raise ValueError("core loop: the controllers must run in lockstep")
        uav = presets.uav_limits(params["uav_preset"])
        settings = _fields(TrackingSettings, params, replan_period=float(params.get("replan_period", 0.0)))
        goal = float(params["goal_height"])
        guard_horizon = float(params["guard_horizon"])
        self.controller: RouteController
        if kind == "mpc":  # min_height 0: replaced by the search area's below, as in the nodes
            config = _fields(MpcConfig, params, goal_height=goal, min_height=0.0)
            self.controller = MpcTrackingController(uav, config, settings, guard_horizon)
        else:
            cruise = float(params["cruise_speed"])
            config = SimpleConfig(goal_height=goal, min_height=0.0, cruise_speed=None if cruise < 0 else cruise,
                                  height_gain=float(params["height_gain"]),
                                  lookahead_time=float(params["terrain_lookahead_time"]),
                                  clearance_margin=float(params["clearance_margin"]))
            self.controller = SimpleController(uav, config, settings, guard_horizon)
        self.controller.set_terrain(Terrain(grid, elevation32))
        # the limits controller_node_base._on_area takes from /search/area, by the same rule
        s = world.scenario
        self.controller.set_safety(limits_from_search_area(
            _polygon_as_received(s.flight_area), float(s.max_altitude), float(s.min_height_above_terrain),
            tuple(_polygon_as_received(z) for z in s.no_fly_zones), float(params["geofence_margin"])))
        self.default_dt = float(params["sim_step"])
        self._last_t: float | None = None
        self._dt = self.default_dt

    def answer(self, v: VehicleState, t: float) -> tuple[np.ndarray, float]:
        """The setpoint for the odometry of ``v`` stamped ``t`` (the node's hover on errors)."""
        yaw = _yaw_as_received(v.yaw)
        bvx, bvy = frames.map_to_body_velocity(v.vx, v.vy, v.yaw)
        state = ControllerState(t, np.array([v.x, v.y, v.z], dtype=float),
                                np.array([*frames.body_to_map_velocity(bvx, bvy, yaw), v.vz]), yaw)
        if self._last_t is not None and 0.0 < t - self._last_t <= 1.0:
            self._dt = t - self._last_t
        self._last_t = t
        try:
            command = self.controller.step(state, self._dt)
        except Exception:  # noqa: BLE001 - the node answers a failed step with a hover, and goes on
            command = self.controller.hover("error")
        velocity = np.asarray(command.velocity, dtype=float)
        if not (np.all(np.isfinite(velocity)) and math.isfinite(command.yaw_rate)):
            return np.zeros(3), 0.0
        return velocity, float(command.yaw_rate)


# --- the loop -------------------------------------------------------------------------
def run_core_loop(config: MissionConfig, duration: float | None = None,
                  on_capture: CaptureCallback | None = None) -> CoreLoopResult:
    """Fly ``config`` for ``duration`` simulated seconds (default: the mission's end time;
    it also ends at the mission's eta target) in this process; see the module doc.
    ``on_capture`` is called with every capture before it is accounted."""
    if config.autopilot != "sim" or config.camera.images:
        raise ValueError("core loop: only autopilot sim and no camera images are supported")
    wall_start = time.perf_counter()
    params = mission_parameters(config)
    world = _search_world(params["terrain_server"])
    grid = world.terrain.grid
    elevation32 = _as_float32(world.terrain.elevation)
    sim = _sim_world(params["sim_uav"], grid, elevation32)
    pose_ns = pose_period_ns(float(params["sim_uav"]["pose_period"]), sim.dt_ns)
    coverage = _Coverage(params["coverage_node"], grid, elevation32, _as_float32(world.prior), world.terrain.anchor)
    planner = _Planner(params["planner"], world) if config.planner == "hedac" else _Lawnmower(params["planner"], world)
    controllers = {u.id: _Controller(params[f"controller_{u.id}"], config.controller, world, grid, elevation32)
                   for u in config.uavs}
    end_ns = int(round((config.end_time() if duration is None else duration) * NS))
    h_min, ceiling = world.scenario.min_height_above_terrain, world.scenario.max_altitude
    lowest = {v.uav_id: math.inf for v in sim.vehicles}
    climbed = {v.uav_id: False for v in sim.vehicles}
    highest = {v.uav_id: -math.inf for v in sim.vehicles}
    outside = {v.uav_id: 0.0 for v in sim.vehicles}
    fence = Polygon(_polygon_as_received(world.scenario.flight_area))
    shapely.prepare(fence)
    spent = dict.fromkeys(COMPONENTS, 0.0)
    eta_samples: list[tuple[float, float]] = []
    eta = coverage.state.eta()
    clock = time.perf_counter
    loop_start = clock()
    setup_time = loop_start - wall_start
    now_ns = 0
    while True:
        # the state at now_ns goes out: coverage, planner at epochs, controllers
        t0 = clock()
        t = _stamp_seconds(now_ns)
        with_pose = pose_due(now_ns, pose_ns)  # the pose's readers: the coverage and the planner
        if with_pose:
            for v in sim.vehicles:
                coverage.state.uav(v.uav_id).move_to(v.state.x, v.state.y)
        t1 = clock()
        epoch = None
        for v in sim.vehicles if with_pose else ():
            epoch = planner.offer(v.uav_id, t, v.state.x, v.state.y, _yaw_as_received(v.state.yaw))
        if epoch is not None:
            for uav_id, route in planner.plan(grid, coverage).items():
                controllers[uav_id].controller.set_route(route)
        t2 = clock()
        for v in sim.vehicles:  # each setpoint as the sim takes it from setpoint/velocity (frame map)
            velocity, yaw_rate = controllers[v.uav_id].answer(v.state, t)
            sim.accept_setpoint(v, now_ns, float(velocity[0]), float(velocity[1]), float(velocity[2]), yaw_rate)
        t3 = clock()
        spent["coverage"] += t1 - t0
        spent["planner"] += t2 - t1
        spent["controller"] += t3 - t2
        if now_ns >= end_ns or eta >= config.end_eta_target:
            break
        captures = sim.advance()
        now_ns = sim.now_ns
        for v in sim.vehicles:  # limits, measured on the sim's own terrain
            height = v.state.z - float(grid.sample_bilinear(elevation32, v.state.x, v.state.y))
            climbed[v.uav_id] = climbed[v.uav_id] or height >= h_min
            if climbed[v.uav_id]:
                lowest[v.uav_id] = min(lowest[v.uav_id], height)
            highest[v.uav_id] = max(highest[v.uav_id], v.state.z)
            if not shapely.contains_xy(fence, v.state.x, v.state.y):
                outside[v.uav_id] = max(outside[v.uav_id], float(fence.exterior.distance(Point(v.state.x, v.state.y))))
        t4 = clock()
        spent["sim"] += t4 - t3
        for c in captures:
            eta = coverage.capture(c, on_capture)
            eta_samples.append((c.t_ns / NS, eta))
        spent["coverage"] += clock() - t4
    wall = clock() - loop_start
    return CoreLoopResult(
        sim_time=now_ns / NS, steps=sim.step_count, eta=eta, eta_samples=eta_samples,
        images=coverage.state.counters.images_total,
        distance_flown={u: f.distance_flown for u, f in coverage.state.uavs.items()},
        min_height_above_terrain=lowest, max_altitude=highest, max_outside_flight_area=outside,
        limits={"min_height_above_terrain": float(h_min), "max_altitude": float(ceiling)},
        wall_time=wall, setup_time=setup_time, component_time=spent)


def core_loop_figures(config: MissionConfig, duration: float | None = None) -> dict[str, Any]:
    """The in-process loop's real-time factor and where its time goes, for a benchmark to print:
    ``rtf``, ``sim_time``, ``wall_time``, ``setup_time``, ``eta``, ``images``, ``steps`` and
    ``ms_per_sim_s`` (wall ms per simulated second, per component and ``other``: the loop itself)."""
    result = run_core_loop(config, duration)
    per_sim_s = {name: 1e3 * spent / max(result.sim_time, 1e-9) for name, spent in result.component_time.items()}
    per_sim_s["other"] = 1e3 * (result.wall_time - sum(result.component_time.values())) / max(result.sim_time, 1e-9)
    return {
        "rtf": result.real_time_factor, "sim_time": result.sim_time, "wall_time": result.wall_time,
        "setup_time": result.setup_time, "eta": result.eta, "images": result.images, "steps": result.steps,
        "ms_per_sim_s": per_sim_s,
    }
