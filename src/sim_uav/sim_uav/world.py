"""The simulated world without ROS: N vehicles stepped on the terrain, their cameras'
capture schedule, the setpoints they fly (accepted, rejected, decayed when missing), the
people on the ground and the fault counters.

:class:`SimWorld` is everything sim_uav simulates; the node (:mod:`sim_uav.sim_uav_node`)
only wires it to topics and waits for its peers, and the in-process core loop
(:mod:`sar_mission.core_loop`) steps the very same object. Nothing here reads the wall
clock: simulated time is the integer step count times ``dt_ns``, so a given seed and
sequence of setpoints give bit-identical trajectories.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, Mapping, Sequence

import numpy as np

from sar_common import names, presets
from sar_common.grid import GridSpec
from sar_common.parameters import param
from sar_common import frames
from sim_uav import people as people_model
from sim_uav.camera_render import Person, RenderResult, render_image
from sim_uav.kinematics import HOVER, Setpoint, VehicleState, interpolate, sanitize_setpoint, step

NS = 1_000_000_000
# Ground contact is only sampled when a vehicle is near the highest terrain of its
# neighbourhood (blocks of TERRAIN_BLOCK cells): sampling every step costs more than a step.
TERRAIN_BLOCK = 8
GROUND_MARGIN = 20.0     # [m] far more than one step of the fastest descent

# What became of a setpoint (SimWorld.accept_setpoint)
ACCEPTED = "accepted"
STALE = "stale"            # lockstep: stamped before the current step, ignored
FUTURE = "future"          # lockstep: stamped after the current step, ignored
BAD_FRAME = "bad_frame"    # neither map nor the UAV's base_link: flies hover
NON_FINITE = "non_finite"  # NaN/inf: flies hover


def terrain_block_max(values: np.ndarray) -> list[list[float]]:
    """Highest terrain over each TERRAIN_BLOCK^2-cell block and its 8 neighbours (NaN-free);
    nested lists, since indexing them per step is cheaper than indexing an array."""
    h, w = values.shape
    b = TERRAIN_BLOCK
    padded = np.full((-(-h // b) * b, -(-w // b) * b), -np.inf)
    padded[:h, :w] = np.where(np.isfinite(values), values, -np.inf)
    blocks = padded.reshape(padded.shape[0] // b, b, padded.shape[1] // b, b).max(axis=(1, 3))
    grown = np.pad(blocks, 1, constant_values=-np.inf)
    near = np.max([grown[i:i + blocks.shape[0], j:j + blocks.shape[1]] for i in range(3) for j in range(3)], axis=0)
    return near.tolist()


def ground_height(grid: GridSpec, values: np.ndarray, block_max: list[list[float]],
                  x: float, y: float, z: float = math.inf) -> float:
    """Terrain height under (x, y); -inf where unknown, or where ``z`` is so far above
    every terrain nearby (``block_max`` of :func:`terrain_block_max`) that the ground
    cannot be reached within a step."""
    if z < math.inf:
        rows, cols = len(block_max), len(block_max[0])
        r = min(max(int((y - grid.origin_y) / grid.resolution) // TERRAIN_BLOCK, 0), rows - 1)
        c = min(max(int((x - grid.origin_x) / grid.resolution) // TERRAIN_BLOCK, 0), cols - 1)
        if z > block_max[r][c] + GROUND_MARGIN:
            return -math.inf
    h = float(grid.sample_bilinear(values, x, y))
    return h if math.isfinite(h) else -math.inf


def due_captures(next_capture: int, interval_ns: int, now_ns: int) -> range:
    """Indices j of the captures due by ``now_ns``, from ``next_capture`` on: the camera
    exposes at the exact multiples ``j * interval_ns`` (integer nanoseconds, no drift)."""
    return range(next_capture, now_ns // interval_ns + 1)


def camera_intrinsics(spec: presets.CameraSpec) -> tuple[float, float, float, float]:
    """``(fx, fy, cx, cy)`` [px] of an ideal pinhole ``spec`` in ROS (OpenCV) pixel
    coordinates, which put pixel centres on integers: the centred principal point is at
    ``((w - 1) / 2, (h - 1) / 2)`` and ``fx = (w / 2) / tan(hfov / 2)``."""
    w, h = int(spec.image_width), int(spec.image_height)
    fx = (w / 2.0) / math.tan(spec.horizontal_fov / 2.0)
    fy = (h / 2.0) / math.tan(spec.vertical_fov / 2.0)
    return fx, fy, (w - 1) / 2.0, (h - 1) / 2.0


def per_uav(values: Sequence, count: int, what: str) -> list:
    """A parameter given once for all UAVs or once per UAV, as one entry per UAV."""
    if len(values) == 1:
        return list(values) * count
    if len(values) != count:
        raise ValueError(f"parameter '{what}': give 1 value or one per UAV ({count}), got {len(values)}")
    return list(values)


@dataclass(frozen=True)
class VehicleSpec:
    """One simulated UAV: its limits (Table 2), camera (Table 3), capture interval and
    start offset from home."""

    uav_id: str
    limits: presets.UavLimits
    camera: presets.CameraSpec
    interval_ns: int
    offset: tuple[float, float]


def vehicle_specs(uav_ids: Sequence[str], uav_presets: Sequence[str], camera_presets: Sequence[str],
                  capture_interval: Sequence[float], start_offsets: Sequence[float],
                  start_spacing: float) -> list[VehicleSpec]:
    """The vehicles of sim_uav's parameters of these names; ValueError names the bad one."""
    ids = list(uav_ids)
    if not ids:
        raise ValueError("parameter 'uav_ids' is empty")
    for uav in ids:
        try:
            names.uav_namespace(uav)
        except ValueError as exc:
            raise ValueError(f"parameter 'uav_ids': {exc}") from exc
    if len(set(ids)) != len(ids):
        raise ValueError(f"parameter 'uav_ids' has duplicates: {ids}")
    n = len(ids)
    uav_presets = per_uav(list(uav_presets), n, "uav_presets")
    camera_presets = per_uav(list(camera_presets), n, "camera_presets")
    intervals = per_uav(list(capture_interval), n, "capture_interval")
    offsets = [float(o) for o in start_offsets]
    if len(offsets) % 2:
        raise ValueError(f"parameter 'start_offsets' needs (dx, dy) pairs, got {len(offsets)} values")
    specs = []
    for i, uav in enumerate(ids):
        try:
            limits = presets.uav_limits(uav_presets[i])
            camera = presets.camera_spec(camera_presets[i])
        except KeyError as exc:
            raise ValueError(f"UAV {uav}: {exc.args[0]}") from exc
        interval = float(intervals[i]) if float(intervals[i]) > 0.0 else camera.capture_interval
        interval_ns = int(round(interval * NS)) if math.isfinite(interval) else 0
        if interval_ns <= 0:
            raise ValueError(f"UAV {uav}: capture interval must be positive, got {interval}")
        offset = (offsets[2 * i], offsets[2 * i + 1]) if 2 * i + 1 < len(offsets) else (i * float(start_spacing), 0.0)
        if not all(math.isfinite(o) for o in offset):
            raise ValueError(f"UAV {uav}: start offset must be finite, got {offset}")
        specs.append(VehicleSpec(uav, limits, camera, interval_ns, offset))
    return specs


@dataclass(frozen=True)
class FleetParameters:
    """sim_uav's parameters of the vehicles (:func:`vehicle_specs`)."""

    uav_ids: tuple[str, ...] = field(default=("uav0",), metadata=param("UAV ids (namespaces), one vehicle each"))
    uav_presets: tuple[str, ...] = field(default=("matrice_210_v2",), metadata=param(
        "UAV presets (Table 2), one for all or one per UAV"))
    camera_presets: tuple[str, ...] = field(default=("zenmuse_x5s",), metadata=param(
        "camera presets (Table 3), one for all or one per UAV"))
    capture_interval: tuple[float, ...] = field(default=(0.0,), metadata=param(
        "seconds between images, one for all or one per UAV; <= 0 takes the camera preset's"))
    start_offsets: tuple[float, ...] = field(default=(0.0, 0.0), metadata=param(
        "start (dx, dy) of each UAV from the home point [m], flat list; UAVs without a pair start at "
        "(i * start_spacing, 0)"))
    start_spacing: float = field(default=5.0, metadata=param(
        "east spacing of UAVs without a start offset [m]", min_value=0.0, max_value=1e4))

    def specs(self) -> list[VehicleSpec]:
        return vehicle_specs(self.uav_ids, self.uav_presets, self.camera_presets, self.capture_interval,
                             self.start_offsets, self.start_spacing)


@dataclass(frozen=True)
class WorldConfig:
    """The world's share of sim_uav's parameters (same names)."""

    start_height: float = field(default=0.0, metadata=param(
        "start height above the ground at each start point [m] (0: on the ground)", min_value=0.0, max_value=5000.0))
    start_yaw: float = field(default=0.0, metadata=param(
        "start heading, ENU yaw [rad]", min_value=-math.pi, max_value=math.pi))
    dt: float = field(default=0.1, metadata=param("simulation step [s]", min_value=1e-3, max_value=1.0))
    velocity_time_constant: float = field(default=0.7, metadata=param(
        "first-order time constant of the velocity response [s]", min_value=0.05, max_value=10.0))
    seed: int = field(default=0, metadata=param("seed of the odometry noise generator", min_value=0))
    odometry_noise_std: float = field(default=0.0, metadata=param(
        "std of the position noise added to odom/pose only (not the camera) [m]", min_value=0.0, max_value=100.0))
    lockstep: bool = field(default=True, metadata=param("wait for every controller's setpoint each step"))
    setpoint_decay_time: float = field(default=1.0, metadata=param(
        "time constant of the decay to hover of a setpoint not renewed in time [s]", min_value=0.0, max_value=1e3))
    people_total: int = field(default=people_model.DEFAULT_TOTAL, metadata=param(
        "people spread over the zones in proportion to their expected people", min_value=0, max_value=100_000))
    people_operators: int = field(default=people_model.DEFAULT_OPERATORS, metadata=param(
        "operators standing at the home point", min_value=0, max_value=100))
    people_seed: int = field(default=0, metadata=param(
        "seed of the people placement and the ground texture", min_value=0))
    people_walk_speed: float = field(default=0.0, metadata=param(
        "largest walking speed of the people [m/s] (0: still)", min_value=0.0, max_value=3.0))
    ground_truth_period: float = field(default=5.0, metadata=param(
        "sim seconds between ground-truth updates while people walk", min_value=0.1, max_value=3600.0))

    @property
    def dt_ns(self) -> int:
        """The step in integer nanoseconds (simulated time is a whole number of them)."""
        return int(round(float(self.dt) * NS))

    @classmethod
    def from_parameters(cls, params: Mapping[str, Any]) -> WorldConfig:
        """From parameters of these names, each as its field's type."""
        return cls(**{k: type(f.default)(params[k]) for k, f in cls.__dataclass_fields__.items()})


@dataclass(frozen=True)
class Capture:
    """One camera exposure: at ``t_ns`` exactly, ``state`` interpolated inside the step,
    ``orientation`` the optical frame's quaternion (x, y, z, w) in map."""

    vehicle: SimVehicle
    sequence: int                                # 1, 2, ... per UAV
    t_ns: int
    state: VehicleState
    orientation: tuple[float, float, float, float]


class SimVehicle:
    """One UAV's state, the setpoint it holds and its counters."""

    def __init__(self, spec: VehicleSpec) -> None:
        self.spec = spec
        self.uav_id = spec.uav_id
        self.limits = spec.limits
        self.camera = spec.camera
        self.interval_ns = spec.interval_ns
        self.base_link = names.uav_frame(spec.uav_id, names.BASE_LINK)
        self.state = VehicleState()
        self.prev_state = VehicleState()
        self.held = HOVER                 # setpoint flown over the next step
        self.answered_ns = -1             # stamp of the last accepted setpoint
        self.next_capture = 1             # index j of the next capture at j * interval
        self.captures_sent = 0
        self.images_acked = 0
        self.images_rendered = 0
        self.last_image_ns = -1           # stamp of the last image published
        self.detected_image_ns = -1       # the latest image stamp its detector answered
        self.images_detected = 0
        self.detection_timeouts = 0
        self.setpoint_timeouts = 0
        self.ack_timeouts = 0
        self.rejected_setpoints = 0
        self.stale_setpoints = 0
        self.future_setpoints = 0
        self.bad_frame_setpoints = 0

    def counters(self) -> dict[str, int]:
        return {
            "captures": self.captures_sent,
            "images_rendered": self.images_rendered,
            "images_acked": self.images_acked,
            "images_detected": self.images_detected,
            "detection_timeouts": self.detection_timeouts,
            "setpoint_timeouts": self.setpoint_timeouts,
            "ack_timeouts": self.ack_timeouts,
            "rejected_setpoints": self.rejected_setpoints,
            "stale_setpoints": self.stale_setpoints,
            "future_setpoints": self.future_setpoints,
            "bad_frame_setpoints": self.bad_frame_setpoints,
        }


class SimWorld:
    """The vehicles, the terrain under them and the people; :meth:`advance` is one step.

    Use: :meth:`set_terrain`, :meth:`start`, then per step the setpoints
    (:meth:`accept_setpoint`, or :meth:`miss_setpoint` when none came) and :meth:`advance`.
    """

    def __init__(self, specs: Sequence[VehicleSpec], config: WorldConfig = WorldConfig()) -> None:
        if not specs:
            raise ValueError("a world needs at least one vehicle")
        self.config = config
        self.dt_ns = config.dt_ns
        self._dt = config.dt_ns / NS
        self._tau = config.velocity_time_constant
        self.vehicles = [SimVehicle(s) for s in specs]
        self.by_id = {v.uav_id: v for v in self.vehicles}
        self.step_count = 0
        self.now_ns = 0
        self.grid: GridSpec | None = None
        self.elevation: np.ndarray | None = None
        self._block_max: list[list[float]] = [[math.inf]]
        self._rng = np.random.default_rng(config.seed)
        self.people: list[Person] = []
        self.people_placed = False
        self._walking = False
        self._ground_truth_next_ns = 0

    @classmethod
    def from_parameters(cls, params: Mapping[str, Any]) -> SimWorld:
        """The world of sim_uav's parameters (names as in its YAML); ValueError on bad ones."""
        fleet = FleetParameters(**{k: params[k] for k in FleetParameters.__dataclass_fields__})
        return cls(fleet.specs(), WorldConfig.from_parameters(params))

    # ------------------------------------------------------------------ the ground
    def set_terrain(self, grid: GridSpec, values: np.ndarray) -> None:
        """The elevation the vehicles fly over (replaces any earlier one)."""
        if not np.isfinite(values).any():
            raise ValueError("terrain without a single finite cell")
        self.grid, self.elevation = grid, values
        self._block_max = terrain_block_max(values)

    @property
    def has_terrain(self) -> bool:
        return self.grid is not None

    def ground(self, x: float, y: float, z: float = math.inf) -> float:
        """Terrain height under (x, y) (:func:`ground_height`; needs the terrain)."""
        return ground_height(self.grid, self.elevation, self._block_max, x, y, z)

    def start(self) -> list[str]:
        """Every vehicle at rest at its start point, ``start_height`` above the ground, at
        t = 0; the UAVs whose start point has no terrain (they start at z = start_height)."""
        unknown = []
        for v in self.vehicles:
            x, y = v.spec.offset
            ground = self.ground(x, y)
            if not math.isfinite(ground):
                unknown.append(v.uav_id)
                ground = 0.0
            v.state = VehicleState(x=x, y=y, z=ground + self.config.start_height, yaw=self.config.start_yaw, t=0.0)
            v.prev_state = v.state
        return unknown

    # ------------------------------------------------------------------ setpoints
    def accept_setpoint(self, v: SimVehicle, stamp_ns: int, vx: float, vy: float, vz: float, yaw_rate: float,
                        frame_id: str = "") -> str:
        """Take a setpoint/velocity for ``v`` (ENU in ``map`` or ``""``, or in its base_link);
        returns one of ACCEPTED, STALE, FUTURE (ignored), BAD_FRAME, NON_FINITE (hover held)."""
        if self.config.lockstep:
            if stamp_ns < self.now_ns:
                v.stale_setpoints += 1
                return STALE
            if stamp_ns > self.now_ns:
                v.future_setpoints += 1
                return FUTURE
        outcome = ACCEPTED
        try:
            vx, vy = frames.setpoint_velocity_enu(frame_id, v.base_link, vx, vy, v.state.yaw)
            setpoint = Setpoint(vx, vy, vz, yaw_rate)
        except frames.SetpointFrameError:
            v.bad_frame_setpoints += 1
            setpoint, outcome = HOVER, BAD_FRAME
        setpoint, rejected = sanitize_setpoint(setpoint)
        if rejected:
            v.rejected_setpoints += 1
            outcome = NON_FINITE
        v.held = setpoint
        v.answered_ns = stamp_ns
        return outcome

    def decay_held(self, v: SimVehicle) -> None:
        """A step without a fresh setpoint: brake towards hover.

        The held setpoint decays with ``setpoint_decay_time``; it is first capped at the
        current velocity, so a vehicle that was still accelerating towards its last
        command does not speed up any further.
        """
        decay = self.config.setpoint_decay_time
        if decay <= 0.0:
            v.held = HOVER
            return
        f = math.exp(-self._dt / decay)
        h, s = v.held, v.state
        hx, hy = h.vx, h.vy
        if math.hypot(hx, hy) > s.horizontal_speed:
            hx, hy = s.vx, s.vy
        hz = h.vz if abs(h.vz) <= abs(s.vz) else s.vz
        v.held = Setpoint(hx * f, hy * f, hz * f, h.yaw_rate * f)

    def miss_setpoint(self, v: SimVehicle) -> None:
        """The lockstep waited in vain for ``v``'s setpoint: count it and brake."""
        v.setpoint_timeouts += 1
        self.decay_held(v)

    # ------------------------------------------------------------------ stepping
    def advance(self) -> list[Capture]:
        """One step: every vehicle to ``now_ns + dt_ns`` with the setpoint it holds; the
        captures that fell due in the step, per vehicle in order."""
        self.step_count += 1
        now_ns = self.now_ns = self.step_count * self.dt_ns
        dt, tau, t = self._dt, self._tau, now_ns / NS
        ground = self.ground
        for v in self.vehicles:
            s = v.prev_state = v.state
            # time from the integer step count: no drift
            v.state = replace(step(s, v.held, v.limits, dt, tau, ground(s.x, s.y, s.z)), t=t)
        captures: list[Capture] = []
        for v in self.vehicles:
            for index in due_captures(v.next_capture, v.interval_ns, now_ns):
                t_ns = index * v.interval_ns
                v.next_capture = index + 1
                s = interpolate(v.prev_state, v.state, t_ns / NS)
                v.captures_sent += 1
                captures.append(Capture(v, v.captures_sent, t_ns, s, frames.camera_optical_orientation(s.yaw)))
        return captures

    def odometry_position(self, s: VehicleState) -> tuple[float, float, float]:
        """The position odometry reports: ``s``'s plus ``odometry_noise_std`` noise (the
        camera poses stay exact)."""
        std = self.config.odometry_noise_std
        if std <= 0.0:
            return s.x, s.y, s.z
        nx, ny, nz = self._rng.normal(0.0, std, 3)
        return s.x + float(nx), s.y + float(ny), s.z + float(nz)

    def render(self, capture: Capture, downscale: float) -> RenderResult:
        """The capture's image (:func:`sim_uav.camera_render.render_image`, the people at
        its time); ValueError where it cannot be rendered."""
        s = capture.state
        v = capture.vehicle
        result = render_image(self.grid, self.elevation, (s.x, s.y, s.z), v.camera, orientation=capture.orientation,
                              people=self.people, time=capture.t_ns / NS, seed=self.config.people_seed,
                              downscale=downscale)
        v.images_rendered += 1
        return result

    # ------------------------------------------------------------------ people
    def place_people(self, zones: Sequence[people_model.ZoneSpec]) -> list[Person]:
        """Place the people in ``zones`` (:func:`sim_uav.people.place_people`), once: later
        calls keep them where they are. ValueError where they cannot be placed."""
        if not self.people_placed:
            c = self.config
            self.people = people_model.place_people(zones, c.people_total, c.people_operators, c.people_seed,
                                                    c.people_walk_speed)
            self.people_placed = True
            self._walking = people_model.any_walking(self.people)
        return self.people

    def ground_truth_due(self) -> bool:
        """Walking people and a ground-truth period passed since the last :meth:`ground_truth`."""
        return self._walking and self.now_ns >= self._ground_truth_next_ns

    def ground_truth(self) -> np.ndarray:
        """(n, 3) positions of the people now, z on the terrain (NaN where there is none)."""
        xy = people_model.positions(self.people, self.now_ns / NS)
        out = np.full((len(xy), 3), math.nan)
        for i, (x, y) in enumerate(xy):
            out[i, 0], out[i, 1] = float(x), float(y)
            if self.has_terrain:
                out[i, 2] = self.ground(float(x), float(y))  # -inf where unknown
        out[~np.isfinite(out[:, 2]), 2] = math.nan
        self._ground_truth_next_ns = self.now_ns + int(round(self.config.ground_truth_period * NS))
        return out

    # ------------------------------------------------------------------ counters
    def counters(self) -> dict[str, dict[str, int]]:
        """Fault counters per UAV (captures, timeouts, rejected setpoints, ...)."""
        return {v.uav_id: v.counters() for v in self.vehicles}
