"""The per-step logic of the MPC controller node, without rclpy.

:class:`MpcTrackingController` turns (route, terrain, safety limits, vehicle state)
into one guarded velocity setpoint per simulation step:

* the MPC (:class:`mpc.TerrainMpc`) is re-solved every ``replan_period`` seconds
  (0 = every step) from the *commanded* speeds (so that the setpoint sequence stays
  within the acceleration limits across re-solves; the measured speeds take over when
  they drift from the commanded ones by more than ``velocity_reset``) and from the
  measured position advanced by what the vehicle's velocity lag still adds
  (``response_time``), warm-started from the previous plan;
* between re-solves the plan's speeds are interpolated (evaluated one step ahead,
  since the setpoint is held over the coming step). A re-solve is also due at once when
  the inputs change: a guard intervention, new terrain or limits, a new route that leaves
  the old one by more than ``route_change_tolerance`` within the MPC's reach, or the
  vehicle leaving the plan's tube (height off the planned height by more than
  ``tube_height``, or horizontal speed off the planned one by more than ``tube_speed``).
  The default period and its measurements: the package README;
* the horizontal direction and yaw rate come from :func:`route_tracking.follow_route`;
* a failed, infeasible or over-budget solve gives the brake-and-climb fallback plan;
* every setpoint, the fallback included, goes through :class:`sar_common.safety.SetpointGuard`.

:class:`LockstepGate` holds the lockstep rule of docs/ARCHITECTURE.md: answer the
odometry at ``t_k`` only with a route whose planning epoch covers ``t_k``.
"""
from __future__ import annotations

import math
import time
from collections import Counter
from dataclasses import dataclass, field, replace

import numpy as np

from sar_common.parameters import param
from sar_common.presets import UavLimits
from sar_common.safety import GuardResult, SafetyLimits, SetpointGuard

from mpc_controller.mpc import MpcConfig, MpcPlan, MpcState, TerrainMpc
from mpc_controller.route_tracking import Route, Terrain, follow_route, route_deviation, terrain_profile

EPOCH_EPS = 1e-6  # [s] tolerance on stamps (they come as integer nanoseconds)
TAKE_OFF = "take_off"  # the mode (and plan status) of the climb to the minimum height after the start


def planning_epoch(t: float, period: float) -> float:
    """The planning epoch that covers time ``t``: ``floor(t / period) * period``."""
    if not period > 0:
        raise ValueError(f"planning period must be positive, got {period}")
    return math.floor((t + EPOCH_EPS) / period) * period


class LockstepGate:
    """Which odometry may be answered now: the route held must cover its planning epoch.

    ``offer(t, item)`` stores the latest odometry; ``ready()`` returns it (once) when the
    held route's epoch is at least the odometry's epoch. Older pending odometry is
    replaced by newer (the simulator only ever waits for the latest step).

    With ``lockstep=False`` (free running, wall time) any held route covers every
    odometry: it is answered at once with the latest route, never waiting for an epoch.
    """

    def __init__(self, planning_period: float, lockstep: bool = True) -> None:
        if not planning_period > 0:
            raise ValueError(f"planning period must be positive, got {planning_period}")
        self.period = planning_period
        self.lockstep = bool(lockstep)
        self.route_epoch: float | None = None
        self._pending: tuple[float, object] | None = None

    def set_route_epoch(self, epoch: float) -> None:
        if self.route_epoch is None or epoch > self.route_epoch - EPOCH_EPS:
            self.route_epoch = epoch

    def covers(self, t: float) -> bool:
        if not self.lockstep:
            return self.route_epoch is not None
        return self.route_epoch is not None and self.route_epoch >= planning_epoch(t, self.period) - EPOCH_EPS

    def offer(self, t: float, item: object) -> None:
        self._pending = (t, item)

    @property
    def pending_time(self) -> float | None:
        return None if self._pending is None else self._pending[0]

    def ready(self, extra_condition: bool = True) -> tuple[float, object] | None:
        if self._pending is None or not extra_condition or not self.covers(self._pending[0]):
            return None
        out, self._pending = self._pending, None
        return out

    def take(self) -> tuple[float, object] | None:
        """The pending odometry whether or not a route covers it (the link to the planner is lost)."""
        out, self._pending = self._pending, None
        return out


@dataclass(frozen=True)
class VehicleState:
    t: float                 # [s] (sim time)
    position: np.ndarray     # (3,) map ENU [m]
    velocity: np.ndarray     # (3,) map ENU [m/s]
    yaw: float               # [rad]

    @property
    def finite(self) -> bool:
        return bool(np.all(np.isfinite(self.position)) and np.all(np.isfinite(self.velocity))
                    and math.isfinite(self.yaw) and math.isfinite(self.t))


@dataclass(frozen=True)
class Command:
    velocity: np.ndarray          # (3,) ENU [m/s], finite
    yaw_rate: float               # [rad/s], finite
    mode: str                     # mpc | fallback | simple | hover
    guard: GuardResult | None = None
    plan: MpcPlan | None = None
    replanned: bool = False
    height_above_terrain: float = math.nan


@dataclass
class TrackingSettings:
    """Route following and re-solve triggers; the fields but ``replan_period`` are node parameters
    of both controllers (the MPC node declares its own ``replan_period``)."""

    replan_period: float = 0.0        # [s] 0 = re-solve every step
    lookahead_distance: float = field(default=20.0, metadata=param(
        "cross-track law lookahead, at least [m]", min_value=0.1, max_value=1000.0))
    lookahead_time: float = field(default=2.0, metadata=param(
        "cross-track lookahead per m/s of speed [s]", min_value=0.0, max_value=100.0))
    yaw_gain: float = field(default=1.0, metadata=param("yaw P gain [1/s]", min_value=0.0, max_value=100.0))
    corridor_half_width: float = field(default=10.0, metadata=param(
        "terrain is checked this far either side of the route [m]", min_value=0.0, max_value=500.0))
    velocity_reset: float = field(default=4.0, metadata=param(
        "commanded vs measured speed gap that restarts from the measurement [m/s]", min_value=0.01, max_value=100.0))
    response_time: float = field(default=0.7, metadata=param(
        "vehicle velocity lag (first order) the MPC start accounts for [s]", min_value=0.0, max_value=10.0))
    ceiling_margin: float = field(default=2.0, metadata=param(
        "planned distance under the ceiling [m]", min_value=0.0, max_value=1000.0))
    # Re-solve before the period is over when the plan no longer describes the flight:
    tube_height: float = field(default=3.0, metadata=param(
        "re-solve at once when the height is off the plan by more than this [m]", min_value=0.01, max_value=1000.0))
    tube_speed: float = field(default=2.5, metadata=param(
        "re-solve at once when the horizontal speed is off the plan by more than this [m/s]",
        min_value=0.01, max_value=100.0))
    route_change_tolerance: float = field(default=5.0, metadata=param(
        "a new route within this distance of the old one (over the MPC's reach) keeps the plan [m]; "
        "0: every new route re-solves", min_value=0.0, max_value=1000.0))

    def __post_init__(self) -> None:
        if not (self.replan_period >= 0 and self.lookahead_distance > 0 and self.lookahead_time >= 0
                and self.yaw_gain >= 0 and self.corridor_half_width >= 0 and self.velocity_reset > 0
                and self.ceiling_margin >= 0 and self.response_time >= 0 and self.tube_height > 0
                and self.tube_speed > 0 and self.route_change_tolerance >= 0):
            raise ValueError(f"invalid tracking settings {self}")


@dataclass
class ControllerStats:
    steps: int = 0
    solves: int = 0
    fallbacks: int = 0
    take_off_steps: int = 0                 # below the minimum height since the start: climbing, no MPC
    take_off_interventions: int = 0         # the guard's interventions in those steps
    hovers: int = 0
    last_status: str = ""
    last_solve_time: float = math.nan
    max_solve_time: float = 0.0
    statuses: Counter = field(default_factory=Counter)
    solve_times: list[float] = field(default_factory=list)      # [s] wall, every solve
    solve_cpu_times: list[float] = field(default_factory=list)  # [s] this thread's CPU, every solve
    replans: Counter = field(default_factory=Counter)            # why each solve was due

    def solve_time_summary(self) -> dict[str, float]:
        """Mean and p95 of the solves so far [ms], wall and CPU (empty before the first)."""
        if not self.solve_times:
            return {}
        wall, cpu = np.asarray(self.solve_times) * 1e3, np.asarray(self.solve_cpu_times) * 1e3
        return {"solve_time_mean_ms": float(wall.mean()), "solve_time_p95_ms": float(np.percentile(wall, 95)),
                "solve_cpu_mean_ms": float(cpu.mean()), "solve_cpu_p95_ms": float(np.percentile(cpu, 95))}


class RouteController:
    """What every route-following controller shares: terrain, route, guard, hover (no ROS).

    Subclasses choose speed and climb in ``step``; every setpoint goes through
    :meth:`_apply_guard`, so nothing leaves the controller unchecked.
    """

    def __init__(self, uav: UavLimits, min_height: float, settings: TrackingSettings | None,
                 guard_horizon: float) -> None:
        self.uav = uav
        self.settings = settings or TrackingSettings()
        self.guard_horizon = guard_horizon
        self.terrain: Terrain | None = None
        self.route: Route | None = None
        self.safety = SafetyLimits(min_height)
        self.guard: SetpointGuard | None = None
        self.stats = ControllerStats()
        self._cmd_vh: float | None = None  # the last commanded speeds: rate limits hold across steps
        self._cmd_vz: float | None = None
        self._route_s: float | None = None

    # --- inputs ---------------------------------------------------------------------
    @property
    def min_height(self) -> float:
        return self.safety.min_height_above_terrain

    def set_terrain(self, terrain: Terrain) -> None:
        self.terrain = terrain
        self._rebuild_guard()

    def set_safety(self, limits: SafetyLimits) -> None:
        self.safety = limits
        self._rebuild_guard()

    def set_route(self, route: Route) -> None:
        self.route = route
        self._route_s = None  # a new route starts at the UAV: the first projection is global
        self._inputs_changed()

    @property
    def ready(self) -> bool:
        return self.terrain is not None and self.route is not None

    def _rebuild_guard(self) -> None:
        if self.terrain is None:
            self.guard = None
            return
        self.guard = SetpointGuard(self.safety, self.terrain.height, self.uav, self.guard_horizon,
                                   sample_spacing=min(2.0, 0.5 * self.terrain.resolution))
        self._inputs_changed()

    def _inputs_changed(self) -> None:
        """Hook: the route or the limits changed."""

    def project(self, state: VehicleState):
        """The UAV's projection on the route, kept near the previous one (see Route.project)."""
        assert self.route is not None
        window = self.uav.horizontal_speed_max * 5.0 + 50.0
        projection = self.route.project(state.position[:2], self._route_s, window)
        self._route_s = projection.s
        return projection

    # --- outputs --------------------------------------------------------------------
    def hover(self, reason: str = "hover") -> Command:
        """A zero-velocity setpoint (the safe answer to unusable input)."""
        self.stats.hovers += 1
        self._cmd_vh = self._cmd_vz = None
        self._inputs_changed()
        return Command(np.zeros(3), 0.0, "hover")

    def hold(self, state: VehicleState, mode: str) -> Command:
        """Hold position: a zero velocity through the safety guard (which climbs back to the
        minimum height above terrain or out of a fence margin where needed)."""
        if self.guard is None:
            return self.hover()
        result, height = self._apply_guard(state, np.zeros(3), 0.0)
        self._inputs_changed()  # the plan in hand is not what is flown: re-solve when tracking again
        return Command(result.velocity, result.yaw_rate, mode, result, None, False, height)

    def _apply_guard(self, state: VehicleState, velocity: np.ndarray, yaw_rate: float):
        """(guard result, height above terrain); the guarded speeds become the commanded ones."""
        assert self.guard is not None and self.terrain is not None
        result = self.guard.check(state.position, velocity, yaw_rate)
        self._cmd_vh = float(math.hypot(result.velocity[0], result.velocity[1]))
        self._cmd_vz = float(result.velocity[2])
        ground = float(self.terrain.height(state.position[0], state.position[1]))
        return result, float(state.position[2] - ground)


class MpcTrackingController(RouteController):
    """MPC + route following + safety guard for one UAV (no ROS)."""

    mode_name = "mpc"

    def __init__(self, uav: UavLimits, config: MpcConfig | None = None, settings: TrackingSettings | None = None,
                 guard_horizon: float = 0.5) -> None:
        self.config = config or MpcConfig()
        self._force_replan = True
        super().__init__(uav, self.config.min_height, settings, guard_horizon)
        self.mpc = TerrainMpc(uav, self.config)
        self._plan: MpcPlan | None = None
        self._plan_t = -math.inf
        self._taking_off = True  # until the vehicle is first at or above the minimum height

    def _inputs_changed(self) -> None:
        self._force_replan = True

    def set_route(self, route: Route) -> None:
        """A new route re-solves only when it leaves the old one within the MPC's reach: the
        planner republishes its route every epoch, mostly the same path from a new start."""
        previous, forced = self.route, self._force_replan
        super().set_route(route)
        tolerance = self.settings.route_change_tolerance
        if previous is not None and self._plan is not None and self._plan.success and tolerance > 0:
            reach = self.mpc.profile_extent()[1]
            self._force_replan = forced or route_deviation(previous, route, reach) > tolerance

    def _outside_tube(self, state: VehicleState) -> bool:
        """Whether the vehicle has left the plan (height or horizontal speed off by more than the tube)."""
        plan = self._plan
        elapsed = state.t - self._plan_t
        planned_z = float(np.interp(elapsed, plan.t, plan.z))
        planned_vh = float(np.interp(elapsed, plan.t, plan.v_h))
        along = math.hypot(state.velocity[0], state.velocity[1])
        return (abs(state.position[2] - planned_z) > self.settings.tube_height
                or abs(along - planned_vh) > self.settings.tube_speed)

    @property
    def plan(self) -> MpcPlan | None:
        """The plan being flown (the last solve's result)."""
        return self._plan

    def step(self, state: VehicleState, dt: float) -> Command:
        """The guarded setpoint to hold from ``state.t`` for the next ``dt`` seconds."""
        if not self.ready:
            raise RuntimeError("controller needs terrain and a route before step()")
        self.stats.steps += 1
        if not state.finite or not (dt > 0 and math.isfinite(dt)):
            return self.hover()
        projection = self.project(state)
        speed_h, speed_z, mode, plan, replanned = self._speeds(state, dt, projection)
        lookahead = max(self.settings.lookahead_distance, self.settings.lookahead_time * abs(speed_h))
        route_cmd = follow_route(self.route, state.position[:2], state.yaw, speed_h, self.uav.yaw_rate_max,
                                 lookahead, self.settings.yaw_gain, projection)
        velocity = np.array([route_cmd.velocity_xy[0], route_cmd.velocity_xy[1], speed_z])
        return self._guarded(state, velocity, route_cmd.yaw_rate, mode, plan, replanned)

    def _guarded(self, state: VehicleState, velocity: np.ndarray, yaw_rate: float, mode: str,
                 plan: MpcPlan | None, replanned: bool) -> Command:
        # What was commanded (after the guard) becomes the start of the next plan.
        result, height = self._apply_guard(state, velocity, yaw_rate)
        if mode == TAKE_OFF:
            self.stats.take_off_interventions += len(result.interventions)
        if result.intervened and any(n not in ("yaw_rate_limit",) for n in result.interventions):
            self._force_replan = True
        return Command(result.velocity, result.yaw_rate, mode, result, plan, replanned, height)

    def _initial_state(self, state: VehicleState) -> tuple[float, float, float, float]:
        """(v_h0, v_z0, z0, s0): the MPC starts from the commanded speeds, and from where the
        vehicle will be once its velocity lag (``response_time``) has caught up with them --
        with a first-order lag the position still moves by ``tau * (v_measured - v_commanded)``.
        Horizontal speeds are magnitudes (the velocity acts along the yaw, which follows
        the route)."""
        along = float(math.hypot(state.velocity[0], state.velocity[1]))
        measured_z = float(state.velocity[2])
        z = float(state.position[2])
        # Restart from the measurement when the vehicle does not follow the commands (beyond
        # what its lag explains), but not while braking in the fallback: the lag gap is
        # then expected and restarting would speed the vehicle up again.
        in_fallback = self._plan is not None and not self._plan.success
        if self._cmd_vh is None or self._cmd_vz is None or (not in_fallback and (
                abs(self._cmd_vh - along) > self.settings.velocity_reset
                or abs(self._cmd_vz - measured_z) > self.settings.velocity_reset)):
            return along, measured_z, z, 0.0
        tau = self.settings.response_time
        return self._cmd_vh, self._cmd_vz, z + tau * (measured_z - self._cmd_vz), tau * (along - self._cmd_vh)

    def _below_minimum_since_start(self, state: VehicleState) -> bool:
        """The take-off: from the start until the vehicle is first at or above the minimum
        height above the terrain below it (unknown terrain ends it: the MPC and guard judge)."""
        if self._taking_off:
            height = float(state.position[2] - self.terrain.height(float(state.position[0]), float(state.position[1])))
            self._taking_off = height < self.min_height
        return self._taking_off

    def _speeds(self, state: VehicleState, dt: float, projection) -> tuple[float, float, str, MpcPlan | None, bool]:
        assert self.route is not None and self.terrain is not None
        if self._below_minimum_since_start(state):
            # No plan can keep a minimum the vehicle is still below: every solve would be
            # infeasible and end in the brake-and-climb fallback. Climb with that plan at
            # once, counted as take-off steps, not as solves and fallbacks.
            v_h0, v_z0, z0, _ = self._initial_state(state)
            self._plan = replace(self.mpc.fallback_plan(MpcState(z0, v_h0, v_z0)), status=TAKE_OFF)
            self._plan_t = state.t
            self.stats.take_off_steps += 1
            v_h, v_z = self._plan.velocity_at(dt)
            return v_h, v_z, TAKE_OFF, self._plan, True
        if self._plan is None:
            due = "first"
        elif self._force_replan:
            due = "inputs"
        elif not self._plan.success:
            due = "fallback"
        elif state.t - self._plan_t >= self.settings.replan_period - 1e-9:
            due = "period"
        elif self._outside_tube(state):
            due = "tube"
        else:
            due = ""
        replanned = False
        if due:
            v_h0, v_z0, z0, s0 = self._initial_state(state)
            behind, ahead = self.mpc.profile_extent()
            profile = terrain_profile(self.route, projection.s + s0, ahead, self.terrain,
                                      corridor_half_width=self.settings.corridor_half_width, behind=behind)
            ceiling = self.safety.max_altitude - self.settings.ceiling_margin
            warm = self._plan if self._plan is not None and self._plan.success else None
            cpu_start = time.thread_time()
            plan = self.mpc.solve(MpcState(z0, v_h0, v_z0), profile, ceiling=ceiling,
                                  min_height=self.min_height, warm=warm, warm_shift=state.t - self._plan_t)
            self.stats.solve_cpu_times.append(time.thread_time() - cpu_start)
            self.stats.solve_times.append(plan.solve_time)
            self.stats.replans[due] += 1
            self._plan, self._plan_t = plan, state.t
            self._force_replan = False
            replanned = True
            self.stats.solves += 1
            self.stats.last_status = plan.status
            self.stats.statuses[plan.status] += 1
            self.stats.last_solve_time = plan.solve_time
            self.stats.max_solve_time = max(self.stats.max_solve_time, plan.solve_time)
            if not plan.success:
                self.stats.fallbacks += 1
        plan = self._plan
        assert plan is not None
        v_h, v_z = plan.velocity_at(state.t - self._plan_t + dt)
        return v_h, v_z, ("mpc" if plan.success else "fallback"), plan, replanned
