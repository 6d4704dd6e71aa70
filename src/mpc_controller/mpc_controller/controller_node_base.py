"""ROS plumbing shared by the MPC and the simple controller nodes (one UAV each).

The node runs in the UAV's namespace (``--ros-args -r __ns:=/uav0``) and uses relative
per-UAV names from :mod:`sar_common.names`:

- in: ``odom`` (nav_msgs/Odometry; twist in the body frame, REP-105), ``planner/route``
  (nav_msgs/Path; header stamp = planning epoch), ``planner/heading``, and the latched
  global ``/terrain/elevation`` and ``/search/area``;
- out: ``setpoint/velocity`` (geometry_msgs/TwistStamped, frame ``map``, ENU velocity,
  ``angular.z`` = yaw rate) stamped exactly with the odometry it answers, and
  ``controller/status`` (diagnostic_msgs/DiagnosticStatus, :mod:`mpc_controller.node_status`).

Lockstep (``lockstep: false``: free running) and the answers to NaN odometry and failed
steps: the package README; link loss (``link_loss_timeout`` > 0): :mod:`mpc_controller.link_loss`.
"""
from __future__ import annotations

import dataclasses
import math
import time
import traceback
from typing import Callable

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry, Path
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sar_interfaces.msg import HeadingReference, RasterField, SearchArea

from sar_common import names
from sar_common.cdr import CdrDecodeError, decode_odometry, decode_path_poses, encode_twist_stamped
from sar_common.presets import UavLimits, uav_limits
from sar_common.ros import qos, state_msgs
from sar_common.ros.conversions import raster_from_msg, safety_limits_from_msg, time_to_seconds
from sar_common.ros.node_main import run_node
from sar_common.ros.params import declare_dataclass

from mpc_controller import link_loss, node_status
from mpc_controller.controller import EPOCH_EPS, Command, LockstepGate, TrackingSettings, VehicleState
from mpc_controller.messages import odometry_to_state, poses_to_route
from mpc_controller.node_config import ControllerNodeConfig
from mpc_controller.route_tracking import Route, Terrain


class ControllerNodeBase(Node):
    """Base node: parameters common to both controllers, subscriptions, lockstep, status."""

    node_name = ""
    # The (config dataclass, prefix) pairs whose fields are this node's parameters.
    parameter_schemas: tuple[tuple[type, str], ...] = (
        (ControllerNodeConfig, ""), (TrackingSettings, ""), (link_loss.LinkLossSettings, ""))

    def __init__(self, **kwargs) -> None:
        super().__init__(self.node_name, **kwargs)
        ns = self.get_namespace().strip("/")
        self.node_config: ControllerNodeConfig = declare_dataclass(
            self, ControllerNodeConfig, defaults={"uav_id": ns or "uav0"})
        self.uav_id = self.node_config.uav_id
        if ns and ns != self.uav_id:
            self.get_logger().warning(
                f"uav_id '{self.uav_id}' differs from the namespace '/{ns}'; topics follow the namespace")
        self.uav: UavLimits = uav_limits(self.node_config.uav_preset)
        self.settings: TrackingSettings = declare_dataclass(self, TrackingSettings)
        self.link = link_loss.LinkLossPolicy(declare_dataclass(self, link_loss.LinkLossSettings))
        self._watch = link_loss.LinkWatch(self.link, self.node_config.lockstep, self.node_config.link_catch_up_time,
                                          EPOCH_EPS)
        self.controller = self.make_controller()
        self.gate = LockstepGate(self.node_config.planning_period, self.node_config.lockstep)
        self.heading: float | None = None
        self._last_t: float | None = None
        self._dt = self.node_config.sim_step
        self._counters = node_status.StepCounters()
        self._last_command: Command | None = None
        self._waiting_logged_for: float | None = None
        self._area_received = False
        self._last_mode = ""

        self.setpoint_pub = self.create_publisher(TwistStamped, names.SETPOINT, qos.RELIABLE)
        self.status_pub = self.create_publisher(DiagnosticStatus, names.CONTROLLER_STATUS, qos.RELIABLE)
        self.create_subscription(RasterField, names.TERRAIN_ELEVATION, self._on_terrain, qos.LATCHED)
        self.create_subscription(SearchArea, names.SEARCH_AREA, self._on_area, qos.LATCHED)
        self.create_subscription(Path, names.REFERENCE_ROUTE, self._on_route, qos.LATEST, raw=True)  # sar_common.cdr
        self.create_subscription(HeadingReference, names.REFERENCE_HEADING, self._on_heading, qos.LATEST)
        self.create_subscription(Odometry, names.ODOMETRY, self._on_odometry, qos.RELIABLE, raw=True)  # sar_common.cdr
        if self.link.settings.enabled:
            self.create_timer(0.1, self._check_link, clock=Clock(clock_type=ClockType.STEADY_TIME))
        c = self.node_config
        self.get_logger().info(
            f"{self.node_name} for {self.uav_id} ({self.uav.name}): goal {c.goal_height:.0f} m above terrain "
            f"(the minimum comes with {names.SEARCH_AREA}), planning period {c.planning_period:g} s, "
            f"{'lockstep' if c.lockstep else 'free running'}")

    # --- subclass interface -------------------------------------------------------------
    def make_controller(self):
        raise NotImplementedError

    def status_values(self) -> list[tuple[str, str]]:
        return []

    # --- inputs -------------------------------------------------------------------------
    def _on_terrain(self, msg: RasterField) -> None:
        try:
            grid, values = raster_from_msg(msg)
            self.controller.set_terrain(Terrain(grid, values))
        except ValueError as exc:
            self.get_logger().error(f"ignoring terrain: {exc}")
            return
        self.get_logger().info(f"terrain {grid.width} x {grid.height} at {grid.resolution:g} m")
        self._try_answer()

    def _on_area(self, msg: SearchArea) -> None:
        """The flight limits (minimum height above terrain, geofence, ceiling) come only from the
        search area, by the rule the MAVLink bridge's guard uses too (safety_limits_from_msg)."""
        try:
            limits = safety_limits_from_msg(msg, self.node_config.geofence_margin)
            self.controller.set_safety(limits)
        except ValueError as exc:
            self.get_logger().error(f"ignoring search area: {exc}")
            return
        self._area_received = True
        fence = 0 if limits.geofence is None else len(limits.geofence)
        self.get_logger().info(f"search area: geofence {fence} vertices, ceiling {limits.max_altitude:g} m, "
                               f"min height {limits.min_height_above_terrain:g} m")
        goal = self.node_config.goal_height
        if goal < limits.min_height_above_terrain:
            self.get_logger().warning(
                f"goal_height {goal:g} m is below the search area's minimum height above terrain "
                f"{limits.min_height_above_terrain:g} m: flying at the minimum")
        self._try_answer()

    def _on_heading(self, msg: HeadingReference) -> None:
        if math.isfinite(msg.heading):
            self.heading = float(msg.heading)

    def _on_route(self, data: bytes) -> None:
        try:
            (sec, nanosec), poses = decode_path_poses(data)
            route = poses_to_route(poses, self.heading)
        except ValueError as exc:  # CdrDecodeError included
            self._counters.ignored_routes += 1
            self.get_logger().error(f"ignoring route ({self._counters.ignored_routes} so far): {exc}",
                                    throttle_duration_sec=5.0)
            return
        epoch = sec + nanosec * 1e-9  # (time_to_seconds' sum)
        meaning = self._watch.on_route(epoch, time.monotonic())
        if meaning == link_loss.STALE:
            return  # a route from before the loss, delivered late: keep the link-loss behaviour
        if meaning == link_loss.RESTORED:
            t = self.gate.pending_time if self.gate.pending_time is not None else self._last_t
            self.get_logger().warning(
                f"link to the planner restored at t={t if t is not None else float('nan'):.3f} s "
                f"(route of epoch {epoch:.3f} s): following its routes again")
        self.controller.set_route(route)
        self.gate.set_route_epoch(epoch)
        self._try_answer()

    def _on_odometry(self, data: bytes) -> None:
        try:
            msg = decode_odometry(data)
        except CdrDecodeError as exc:  # no stamp to answer: nothing this node can do but say so
            self._counters.undecodable_odometry += 1
            self.get_logger().error(f"ignoring odometry ({self._counters.undecodable_odometry} so far): {exc}",
                                    throttle_duration_sec=5.0)
            return
        state = odometry_to_state(msg)
        stamp = state_msgs.time_msg(msg.header.stamp)
        if not state.finite:
            # Nothing to plan with: answer at once with a hover, never with NaN.
            self._counters.nan_odometry += 1
            self.get_logger().error(f"non-finite odometry at t={state.t:.3f} s: holding hover "
                                    f"({self._counters.nan_odometry} so far)", throttle_duration_sec=5.0)
            self._publish(stamp, self.controller.hover("nan_odometry"), state)
            return
        self.link.see_position(float(state.position[0]), float(state.position[1]))
        if self.gate.pending_time is None:
            self._watch.waiting_since = time.monotonic()
        self.gate.offer(state.t, (stamp, state))
        if self.link.lost:
            self._answer_link_lost()
            return
        self._try_answer()

    # --- link loss ----------------------------------------------------------------------
    def _check_link(self) -> None:
        """Steady-clock timer: declare the link lost when the pending odometry (free running:
        the last route) has waited ``link_loss_timeout`` wall seconds."""
        if self.link.lost or not self.controller.ready or not self._area_received:
            return
        if not self._watch.timed_out(time.monotonic(), self.gate.pending_time is not None):
            return
        t = self.gate.pending_time if self.gate.pending_time is not None else (self._last_t or 0.0)
        self._watch.declare_lost(t, self.gate.route_epoch)
        self.get_logger().warning(
            f"no route from the planner for {self.link.settings.timeout:g} s (wall) at t={t:.3f} s: link lost "
            f"(#{self.link.losses}); flying the last route for {self.link.settings.keep_route_s:g} s, then "
            f"holding{', then returning home' if self.link.settings.return_home else ''}")
        self._answer_link_lost()

    def _answer_link_lost(self) -> None:
        """Answer the pending odometry with the link-loss phase's guarded setpoint."""
        pending = self.gate.take()
        if pending is None:
            return
        _, (stamp, state) = pending
        x, y = float(state.position[0]), float(state.position[1])
        phase = self.link.phase_at(state.t, x, y)

        def step() -> Command:
            home = self._watch.home_route(phase, x, y)
            if home is not None:
                self.controller.set_route(Route(np.array(home, dtype=float)))
            if phase in (link_loss.KEEP_ROUTE, link_loss.RETURN_HOME):
                return dataclasses.replace(self.controller.step(state, self._dt), mode=phase)
            return self.controller.hold(state, phase)

        self._answer(stamp, state, step, "link-loss step")

    # --- answering ----------------------------------------------------------------------
    def _try_answer(self) -> None:
        # no setpoint before the flight limits are known (the search area)
        ready = self.gate.ready(self.controller.ready and self._area_received)
        if ready is None:
            t = self.gate.pending_time
            if t is not None and self._waiting_logged_for != t:
                self._waiting_logged_for = t
                what = ("terrain" if self.controller.terrain is None else
                        f"the search area on {names.SEARCH_AREA}" if not self._area_received else
                        "a route covering its epoch")
                self.get_logger().debug(f"odometry t={t:.3f} s waits for {what}")
            return
        _, (stamp, state) = ready
        self._answer(stamp, state, lambda: self.controller.step(state, self._dt), "controller step")

    def _answer(self, stamp, state: VehicleState, step: Callable[[], Command], what: str) -> None:
        """Answer one odometry with ``step()``'s command, timed; a failed step is answered
        with a hover, counted and logged (the node keeps running)."""
        self._begin_step(state.t)
        started = time.perf_counter()
        try:
            command = step()
        except Exception as exc:  # keep running: answer with hover and say why
            self._counters.errors += 1
            self.get_logger().error(f"{what} failed at t={state.t:.3f} s: {exc}\n{traceback.format_exc()}",
                                    throttle_duration_sec=5.0)
            command = self.controller.hover("error")
        self._counters.step_time += time.perf_counter() - started
        self._publish(stamp, command, state)

    def _begin_step(self, t: float) -> None:
        """An odometry at ``t`` is answered: its wait ends; dt from the last one (if plausible)."""
        self._watch.waiting_since = None
        if self._last_t is not None and 0.0 < t - self._last_t <= 1.0:
            self._dt = t - self._last_t
        self._last_t = t

    def _publish(self, stamp, command: Command, state: VehicleState) -> None:
        v = np.asarray(command.velocity, dtype=float)
        w = float(command.yaw_rate)
        if not (np.all(np.isfinite(v)) and math.isfinite(w)):  # the last line of defence
            v, w = np.zeros(3), 0.0
        # as bytes packed here (sar_common.cdr): the step's one message out, on the loop's critical path
        self.setpoint_pub.publish(encode_twist_stamped(state_msgs.time_to_ns(stamp), names.MAP_FRAME,
                                                       (float(v[0]), float(v[1]), float(v[2])), (0.0, 0.0, w)))
        self._counters.steps += 1
        self._last_command = command
        if self._counters.steps % self.node_config.status_every_n_steps == 0 or command.mode != self._last_mode:
            self._publish_status(stamp, command, state)
        self._last_mode = command.mode

    def _publish_status(self, stamp, command: Command, state: VehicleState) -> None:
        level, message = node_status.level_and_message(command)
        values = node_status.status_values(time_to_seconds(stamp), command, self.controller, self._counters,
                                           self._area_received, self.link) + self.status_values()
        self.status_pub.publish(DiagnosticStatus(
            level=bytes([level]), name=self.get_fully_qualified_name(), message=message, hardware_id=self.uav_id,
            values=[KeyValue(key=k, value=v) for k, v in values]))


def run(node_class: type[ControllerNodeBase], args: list[str] | None = None) -> int:
    """Entry point body shared by the node classes of this package."""
    return run_node(node_class, node_class.node_name, args)
