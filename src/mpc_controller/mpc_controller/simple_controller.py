"""The fixed-height, constant-speed controller (the baseline of the closed-loop issue).

It flies the planner's route at a constant ``cruise_speed`` (reached and changed at the
acceleration limits) and holds ``goal_height`` above the terrain with a P-loop on
height (climb rate ``k * error``, clipped to the vertical speed limits and changed no
faster than the vertical acceleration limits). To climb before a rise rather than into
it, the height reference is the higher of ``goal_height`` above the terrain below and
``min_height + margin`` above the highest terrain over the next ``lookahead_time``
seconds of route (a corridor either side). The horizontal direction and yaw rate are the
same as the MPC's (:func:`route_tracking.follow_route`), and every setpoint passes the
safety guard, so where a rise is too steep for the climb rate the guard's brake-and-climb
takes over.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sar_common.parameters import param
from sar_common.presets import UavLimits

from mpc_controller.controller import Command, RouteController, TrackingSettings, VehicleState
from mpc_controller.route_tracking import follow_route, terrain_profile


@dataclass(frozen=True)
class SimpleConfig:
    """The simple controller's settings; the fields with ``param`` are simple_controller node
    parameters (``cruise_speed`` is the node's, < 0 meaning None; the heights come from the node)."""

    goal_height: float = 55.0       # [m] above terrain
    min_height: float = 35.0        # [m] above terrain
    cruise_speed: float | None = None  # [m/s], None = the vehicle's maximum
    height_gain: float = field(default=0.5, metadata=param("height P gain [1/s]", min_value=1e-3, max_value=100.0))
    lookahead_time: float = field(default=10.0, metadata=param(
        "route scanned ahead for rises [s at cruise speed]", name="terrain_lookahead_time",
        min_value=0.0, max_value=600.0))
    clearance_margin: float = field(default=5.0, metadata=param(
        "clearance over the minimum for rises ahead [m]", min_value=0.0, max_value=100.0))

    def __post_init__(self) -> None:
        if not (self.min_height >= 0 and self.goal_height >= self.min_height and self.height_gain > 0
                and self.lookahead_time >= 0 and self.clearance_margin >= 0):
            raise ValueError(f"invalid simple controller config {self}")
        if self.cruise_speed is not None and not (self.cruise_speed >= 0 and math.isfinite(self.cruise_speed)):
            raise ValueError(f"cruise_speed must be finite and >= 0, got {self.cruise_speed}")


class SimpleController(RouteController):
    """Fixed height above terrain, constant speed, along the route; guarded (no ROS)."""

    mode_name = "simple"

    def __init__(self, uav: UavLimits, config: SimpleConfig | None = None, settings: TrackingSettings | None = None,
                 guard_horizon: float = 0.5) -> None:
        self.config = config or SimpleConfig()
        super().__init__(uav, self.config.min_height, settings, guard_horizon)
        cruise = uav.horizontal_speed_max if self.config.cruise_speed is None else self.config.cruise_speed
        self.cruise_speed = float(np.clip(cruise, uav.horizontal_speed_min, uav.horizontal_speed_max))

    def step(self, state: VehicleState, dt: float) -> Command:
        if not self.ready:
            raise RuntimeError("controller needs terrain and a route before step()")
        assert self.terrain is not None and self.route is not None and self.guard is not None
        self.stats.steps += 1
        if not state.finite or not (dt > 0 and math.isfinite(dt)):
            return self.hover()
        uav, c = self.uav, self.config
        # Start from what was commanded (rate limits hold across steps), else the measurement.
        v_h0 = self._cmd_vh if self._cmd_vh is not None else float(math.hypot(*state.velocity[:2]))
        v_z0 = self._cmd_vz if self._cmd_vz is not None else float(state.velocity[2])
        v_h = float(np.clip(self.cruise_speed, v_h0 + uav.horizontal_accel_min * dt,
                            v_h0 + uav.horizontal_accel_max * dt))
        v_h = float(np.clip(v_h, uav.horizontal_speed_min, uav.horizontal_speed_max))

        z = float(state.position[2])
        ground = float(self.terrain.height(state.position[0], state.position[1]))
        target = ground + max(c.goal_height, self.min_height)
        projection = self.project(state)
        ahead = max(c.lookahead_time * max(v_h, 1.0), 1.0)
        profile = terrain_profile(self.route, projection.s, ahead, self.terrain,
                                  corridor_half_width=self.settings.corridor_half_width)
        target = max(target, float(profile.height.max()) + self.min_height + c.clearance_margin)
        ceiling = self.safety.max_altitude - self.settings.ceiling_margin
        target = min(target, ceiling) if math.isfinite(ceiling) else target
        v_z = float(np.clip(c.height_gain * (target - z), uav.vertical_speed_min, uav.vertical_speed_max))
        v_z = float(np.clip(v_z, v_z0 + uav.vertical_accel_min * dt, v_z0 + uav.vertical_accel_max * dt))

        lookahead = max(self.settings.lookahead_distance, self.settings.lookahead_time * v_h)
        route_cmd = follow_route(self.route, state.position[:2], state.yaw, v_h, uav.yaw_rate_max, lookahead,
                                 self.settings.yaw_gain, projection)
        velocity = np.array([route_cmd.velocity_xy[0], route_cmd.velocity_xy[1], v_z])
        result, height = self._apply_guard(state, velocity, route_cmd.yaw_rate)
        return Command(result.velocity, result.yaw_rate, "simple", result, None, False, height)
