"""The setpoint guard: the last check every velocity setpoint passes before it leaves a node.

The guard is deliberately simple and independent of the controller that produced the
setpoint. It predicts where the vehicle would go if it held the setpoint for
``horizon_s`` and then braked at its limits, and:

1. **min height** -- if the height above terrain at the current position or anywhere
   on that predicted path is (or would be) below ``min_height_above_terrain``, the
   setpoint is replaced by *brake and climb* (zero horizontal velocity, maximum climb
   rate);
2. **geofence** -- if the predicted horizontal stop point leaves the flight-area polygon
   (shrunk by ``margin``), the outward horizontal component is removed; if that is not
   enough the vehicle brakes; outside the fence it flies back towards it;
3. **ceiling** -- at or above ``max_altitude`` there is no climb, and a climb that would
   overshoot the ceiling is slowed down. Terrain clearance wins over the ceiling.

It also clips speeds and yaw rate to the vehicle's limits and replaces NaN input by a
hover. Every intervention is named in the result and counted in ``counts``.
Units: metres, seconds, radians; positions and velocities in the ENU ``map`` frame.
"""
from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import shapely
import shapely.ops
from shapely.geometry import Point, Polygon

from sar_common.presets import UavLimits

TerrainHeightFn = Callable[[np.ndarray, np.ndarray], np.ndarray]

# Names of the interventions (keys of SetpointGuard.counts).
NAN_POSITION = "nan_position"
NAN_SETPOINT = "nan_setpoint"
SPEED_LIMIT = "speed_limit"
VERTICAL_SPEED_LIMIT = "vertical_speed_limit"
YAW_RATE_LIMIT = "yaw_rate_limit"
GEOFENCE = "geofence"
GEOFENCE_BRAKE = "geofence_brake"
GEOFENCE_RETURN = "geofence_return"
MIN_HEIGHT = "min_height"
TERRAIN_UNKNOWN = "terrain_unknown"
CEILING = "ceiling"
CEILING_CONFLICT = "ceiling_conflict"
INTERVENTIONS = (
    NAN_POSITION, NAN_SETPOINT, SPEED_LIMIT, VERTICAL_SPEED_LIMIT, YAW_RATE_LIMIT,
    GEOFENCE, GEOFENCE_BRAKE, GEOFENCE_RETURN, MIN_HEIGHT, TERRAIN_UNKNOWN, CEILING,
    CEILING_CONFLICT,
)


@dataclass(frozen=True)
class SafetyLimits:
    """Hard limits of the flight: terrain clearance, ceiling and horizontal geofence."""

    min_height_above_terrain: float          # [m]
    max_altitude: float = math.inf           # [m], map z (metres above the anchor)
    geofence: np.ndarray | None = None       # (N, 2) ENU polygon, or None for no fence
    margin: float = 0.0                      # [m] the fence is shrunk by this much
    no_fly_zones: tuple[np.ndarray, ...] = ()  # (N, 2) ENU polygons inside the fence, grown by margin

    def __post_init__(self) -> None:
        if not (math.isfinite(self.min_height_above_terrain) and self.min_height_above_terrain >= 0.0):
            raise ValueError(f"min_height_above_terrain must be finite and >= 0, got {self.min_height_above_terrain}")
        if math.isnan(self.max_altitude):
            raise ValueError("max_altitude must not be NaN (use inf for no ceiling)")
        if not (math.isfinite(self.margin) and self.margin >= 0.0):
            raise ValueError(f"geofence margin must be finite and >= 0, got {self.margin}")
        if self.geofence is not None:
            fence = np.asarray(self.geofence, dtype=float)
            if fence.ndim != 2 or fence.shape[1] != 2 or fence.shape[0] < 3:
                raise ValueError(f"geofence must be an (N>=3, 2) polygon, got shape {fence.shape}")
            if not np.all(np.isfinite(fence)):
                raise ValueError("geofence vertices must be finite")
            object.__setattr__(self, "geofence", fence)
        zones = []
        for zone in self.no_fly_zones:
            zone = np.asarray(zone, dtype=float)
            if zone.ndim != 2 or zone.shape[1] != 2 or zone.shape[0] < 3 or not np.all(np.isfinite(zone)):
                raise ValueError(f"no-fly zone must be a finite (N>=3, 2) polygon, got shape {zone.shape}")
            zones.append(zone)
        if zones and self.geofence is None:
            raise ValueError("no-fly zones need a geofence (the flight area) around them")
        object.__setattr__(self, "no_fly_zones", tuple(zones))


def limits_from_search_area(flight_area: np.ndarray, max_altitude: float, min_height_above_terrain: float,
                            no_fly_zones: tuple[np.ndarray, ...] = (), margin: float = 0.0) -> SafetyLimits:
    """The guard's limits from a search area (the fields of ``sar_interfaces/SearchArea``): the
    one rule of every guard of the stack (the controller's and the MAVLink bridge's). The
    scenario is the only source of these limits; they travel in /search/area. A ceiling that
    is not finite and positive means none; an empty flight area means no fence (a fence of one
    or two vertices is an error, as are bad values: SafetyLimits validates)."""
    fence = np.asarray(flight_area, dtype=float).reshape(-1, 2)
    ceiling = float(max_altitude)
    return SafetyLimits(
        min_height_above_terrain=float(min_height_above_terrain),
        max_altitude=ceiling if math.isfinite(ceiling) and ceiling > 0.0 else math.inf,
        geofence=fence if len(fence) else None,
        margin=float(margin),
        no_fly_zones=tuple(no_fly_zones),
    )


def allowed_area(geofence: np.ndarray, no_fly_zones: tuple[np.ndarray, ...] | list, margin: float) -> Polygon:
    """Where the guard lets a vehicle be: the fence shrunk by ``margin``, each no-fly zone
    grown by it and cut out; of a fence split in parts, the largest. Planners that must
    keep their waypoints where the guard does not intervene use this same area."""
    outer = Polygon(np.asarray(geofence, dtype=float))
    if not outer.is_valid:
        outer = outer.buffer(0)  # repairs self-touching rings
    inner = outer.buffer(-margin) if margin > 0 else outer
    for zone in no_fly_zones:  # holes in the allowed area
        hole = Polygon(np.asarray(zone, dtype=float))
        inner = inner.difference(hole.buffer(margin) if margin > 0 else hole)
    if inner.is_empty:
        raise ValueError(f"geofence margin {margin} m leaves no flight area")
    if inner.geom_type != "Polygon":  # keep the largest part of a split fence
        inner = max(inner.geoms, key=lambda g: g.area)
    return inner


@dataclass(frozen=True)
class GuardResult:
    velocity: np.ndarray                     # (3,) ENU [m/s], always finite
    yaw_rate: float                          # [rad/s], always finite
    interventions: list[str] = field(default_factory=list)

    @property
    def intervened(self) -> bool:
        return bool(self.interventions)


class SetpointGuard:
    """Checks and, where needed, replaces velocity setpoints (see module docstring)."""

    def __init__(
        self,
        limits: SafetyLimits,
        terrain_height_fn: TerrainHeightFn,
        uav_limits: UavLimits,
        horizon_s: float = 0.5,
        sample_spacing: float = 2.0,
    ) -> None:
        if not (math.isfinite(horizon_s) and horizon_s >= 0.0):
            raise ValueError(f"guard horizon must be finite and >= 0, got {horizon_s}")
        if not (math.isfinite(sample_spacing) and sample_spacing > 0.0):
            raise ValueError(f"guard sample spacing must be positive, got {sample_spacing}")
        self.limits = limits
        self.terrain_height_fn = terrain_height_fn
        self.uav = uav_limits
        self.horizon_s = float(horizon_s)
        self.sample_spacing = float(sample_spacing)
        self.counts: Counter[str] = Counter()
        self.checks = 0
        self._fence: Polygon | None = None
        if limits.geofence is not None:
            self._fence = allowed_area(limits.geofence, limits.no_fly_zones, limits.margin)
            shapely.prepare(self._fence)
            self._fence_boundary = self._fence.boundary  # shapely builds it anew at each access

    # --- public -----------------------------------------------------------
    @property
    def total_interventions(self) -> int:
        return int(sum(self.counts.values()))

    def inside_fence(self, x: np.ndarray | float, y: np.ndarray | float) -> np.ndarray:
        """Whether points lie inside the (shrunk) geofence; all True without a fence."""
        if self._fence is None:
            return np.ones(np.broadcast(np.asarray(x), np.asarray(y)).shape, dtype=bool)
        # on the boundary counts as inside: a point intersects the polygon (one prepared test)
        return shapely.intersects_xy(self._fence, x, y)

    def check(self, position: np.ndarray, velocity: np.ndarray, yaw_rate: float) -> GuardResult:
        """A safe version of the setpoint ``velocity`` (3,), ``yaw_rate`` at ``position`` (3,)."""
        self.checks += 1
        notes: list[str] = []
        position = np.asarray(position, dtype=float).reshape(-1)
        velocity = np.asarray(velocity, dtype=float).reshape(-1)
        if position.shape != (3,) or velocity.shape != (3,):
            raise ValueError(f"position and velocity must have 3 components, got {position.shape}, {velocity.shape}")
        if not np.all(np.isfinite(position)):
            # Without a position nothing can be checked: hover in place.
            return self._result(np.zeros(3), 0.0, [NAN_POSITION])
        yaw_rate = float(yaw_rate)
        if not (np.all(np.isfinite(velocity)) and math.isfinite(yaw_rate)):
            notes.append(NAN_SETPOINT)
            velocity = np.where(np.isfinite(velocity), velocity, 0.0)
            yaw_rate = yaw_rate if math.isfinite(yaw_rate) else 0.0
        velocity, yaw_rate = self._clip_to_vehicle(velocity, yaw_rate, notes)
        velocity = self._geofence(position, velocity, notes)
        climbing_for_terrain = False
        clearance_ok, velocity = self._clearance_ok(position, velocity, notes)
        if not clearance_ok:
            notes.append(MIN_HEIGHT)
            velocity = np.array([0.0, 0.0, self.uav.vertical_speed_max])
            climbing_for_terrain = True
        velocity = self._ceiling(position, velocity, climbing_for_terrain, notes)
        return self._result(velocity, yaw_rate, notes)

    # --- parts --------------------------------------------------------------
    def _result(self, velocity: np.ndarray, yaw_rate: float, notes: list[str]) -> GuardResult:
        self.counts.update(notes)
        return GuardResult(np.asarray(velocity, dtype=float).copy(), float(yaw_rate), notes)

    def _clip_to_vehicle(self, velocity: np.ndarray, yaw_rate: float, notes: list[str]) -> tuple[np.ndarray, float]:
        v = velocity.copy()
        speed = math.hypot(v[0], v[1])
        v_max = self.uav.horizontal_speed_max
        if speed > v_max * (1.0 + 1e-9):
            v[:2] *= v_max / speed
            notes.append(SPEED_LIMIT)
        vz = float(np.clip(v[2], self.uav.vertical_speed_min, self.uav.vertical_speed_max))
        if vz != v[2]:
            v[2] = vz
            notes.append(VERTICAL_SPEED_LIMIT)
        w_max = self.uav.yaw_rate_max
        if abs(yaw_rate) > w_max:
            yaw_rate = math.copysign(w_max, yaw_rate)
            notes.append(YAW_RATE_LIMIT)
        return v, yaw_rate

    def _horizontal_reach(self, speed: float) -> float:
        """Distance flown holding ``speed`` for the horizon, then braking at the limit."""
        brake = abs(self.uav.horizontal_accel_min)
        return speed * self.horizon_s + speed * speed / (2.0 * brake)

    def _geofence(self, position: np.ndarray, velocity: np.ndarray, notes: list[str]) -> np.ndarray:
        if self._fence is None:
            return velocity
        v = velocity.copy()
        p = position[:2]
        if not bool(self.inside_fence(p[0], p[1])):
            # Outside already: head for the nearest point of the fence, no faster than asked
            # (but at least 1 m/s so that a hover outside the fence still returns).
            nearest = self._nearest_boundary_point(p)
            direction = nearest - p
            norm = float(np.linalg.norm(direction))
            speed = min(max(math.hypot(v[0], v[1]), 1.0), self.uav.horizontal_speed_max)
            v[:2] = direction / norm * speed if norm > 1e-9 else 0.0
            notes.append(GEOFENCE_RETURN)
            return v
        speed = math.hypot(v[0], v[1])
        if speed < 1e-9:
            return v
        q = p + v[:2] / speed * self._horizontal_reach(speed)
        if bool(self.inside_fence(q[0], q[1])):
            return v
        # Remove the component along the outward normal at the fence point nearest q.
        nearest = self._nearest_boundary_point(q)
        normal = q - nearest
        n_norm = float(np.linalg.norm(normal))
        if n_norm > 1e-9:
            normal /= n_norm
            outward = float(v[:2] @ normal)
            if outward > 0.0:
                v[:2] -= outward * normal
        notes.append(GEOFENCE)
        speed = math.hypot(v[0], v[1])
        if speed > 1e-9:
            q = p + v[:2] / speed * self._horizontal_reach(speed)
            if not bool(self.inside_fence(q[0], q[1])):
                v[:2] = 0.0
                notes.append(GEOFENCE_BRAKE)
        return v

    def _nearest_boundary_point(self, xy: np.ndarray) -> np.ndarray:
        """Nearest point of the allowed area's boundary: the fence or a no-fly zone's edge."""
        point = shapely.ops.nearest_points(self._fence_boundary, Point(float(xy[0]), float(xy[1])))[0]
        return np.array([point.x, point.y])

    def _predicted_path(self, position: np.ndarray, velocity: np.ndarray) -> tuple[list[float], list[float], list[float]]:
        """x, y and z lists of K points: hold the setpoint for the horizon, then brake both
        axes at the limits. Python floats (about 15 points a check, every control step:
        numpy's per-call cost was most of the guard's time), the arithmetic of numpy's
        ``linspace``, ``clip`` and ``minimum`` element by element."""
        px, py, pz = float(position[0]), float(position[1]), float(position[2])
        vx, vy, vz = float(velocity[0]), float(velocity[1]), float(velocity[2])
        speed = math.hypot(vx, vy)
        a_h = abs(self.uav.horizontal_accel_min)
        a_z = self.uav.vertical_accel_max if vz < 0 else abs(self.uav.vertical_accel_min)
        horizon = self.horizon_s
        t_stop = max(speed / a_h, abs(vz) / a_z if a_z > 0 else 0.0)
        t_end = horizon + t_stop
        reach = self._horizontal_reach(speed)
        n = max(2, int(math.ceil(reach / self.sample_spacing)) + 1, int(math.ceil(t_end / 0.25)) + 1)
        spacing = t_end / (n - 1)
        times = [k * spacing if spacing != 0.0 else k / (n - 1) * t_end for k in range(n - 1)] + [t_end]

        def travelled(v0: float, decel: float) -> list[float]:
            out = []
            stop_after = abs(v0) / decel if decel > 0 and v0 != 0 else 0.0
            half_decel = math.copysign(0.5 * decel, v0)
            for t in times:
                hold = v0 * min(t, horizon)
                braking = max(t - horizon, 0.0)
                if decel <= 0 or v0 == 0:
                    out.append(hold + v0 * braking)
                else:
                    tt = min(braking, stop_after)
                    out.append(hold + v0 * tt - half_decel * tt * tt)
            return out

        d_h = travelled(speed, a_h)
        d_z = travelled(vz, a_z)
        ux, uy = (vx / speed, vy / speed) if speed > 1e-9 else (0.0, 0.0)
        return [px + d * ux for d in d_h], [py + d * uy for d in d_h], [pz + d for d in d_z]

    def _clearance_ok(self, position: np.ndarray, velocity: np.ndarray,
                      notes: list[str]) -> tuple[bool, np.ndarray]:
        """Whether the predicted path keeps the minimum height, and the velocity to go on with."""
        xs, ys, zs = self._predicted_path(position, velocity)
        ground = np.asarray(self.terrain_height_fn(np.array(xs), np.array(ys)), dtype=float).reshape(-1).tolist()
        known = [(z, g) for z, g in zip(zs, ground) if math.isfinite(g)]
        if len(known) < len(ground):
            # Unknown terrain: judge on what is known and allow no descent.
            notes.append(TERRAIN_UNKNOWN)
            if velocity[2] < 0.0:
                velocity = velocity.copy()
                velocity[2] = 0.0
            if not known:
                return True, velocity
        h_min = self.limits.min_height_above_terrain
        return all(z - g >= h_min for z, g in known), velocity

    def _ceiling(self, position: np.ndarray, velocity: np.ndarray, climbing_for_terrain: bool,
                 notes: list[str]) -> np.ndarray:
        ceiling = self.limits.max_altitude
        if not math.isfinite(ceiling) or velocity[2] <= 0.0:
            return velocity
        room = ceiling - position[2]
        decel = abs(self.uav.vertical_accel_min)
        # Largest climb rate that still stops at the ceiling (hold for the horizon, then brake).
        allowed = 0.0
        if room > 0.0:
            h = self.horizon_s
            allowed = -decel * h + math.sqrt((decel * h) ** 2 + 2.0 * decel * room)
        if velocity[2] <= allowed:
            return velocity
        if climbing_for_terrain:
            notes.append(CEILING_CONFLICT)  # terrain clearance wins over the ceiling
            return velocity
        v = velocity.copy()
        v[2] = max(0.0, allowed)
        notes.append(CEILING)
        return v
