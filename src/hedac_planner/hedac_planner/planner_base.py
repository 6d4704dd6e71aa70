"""What the HEDAC and lawnmower planner nodes share: parameters common to both, the
lockstep on the UAVs' poses at epoch boundaries, the search-area subscription and the per-UAV
outputs (reference heading and route). Subclasses implement :meth:`ready` and :meth:`plan`.

Outputs, per UAV and epoch ``t`` (``header.stamp = t``, frame ``map``):

- ``names.REFERENCE_HEADING`` (sar_interfaces/HeadingReference);
- ``names.REFERENCE_ROUTE`` (nav_msgs/Path): pose 0 is the UAV at ``t``, pose k the point
  it reaches after ``k * route_step`` seconds at full speed (its stamp is that predicted
  time), orientation = the heading as a yaw quaternion, z = 0 (the controllers choose
  the height).

With ``lockstep: false`` (free running, e.g. on wall time behind the MAVLink bridge) the
node plans on a timer every ``planning_period`` of node time with the latest pose of
every UAV instead (:class:`hedac_planner.epochs.FreeRunningEpochs`).

Both are published with ``qos.LATEST`` (reliable, transient local), which matches both
volatile and transient-local subscribers.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from geometry_msgs.msg import PoseStamped, Vector3
from nav_msgs.msg import Path
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import QoSRequestedIncompatibleQoSInfo, SubscriptionEventCallbacks
from rclpy.node import Node
from sar_interfaces.msg import HeadingReference, SearchArea
from shapely.geometry.base import BaseGeometry

from hedac_planner.epochs import EpochGate, FreeRunningEpochs
from hedac_planner.lawnmower import search_polygon
from hedac_planner.node_config import PlannerNodeConfig
from sar_common import cdr, frames, names
from sar_common.presets import UavLimits, uav_limits
from sar_common.ros import qos
from sar_common.ros.conversions import polygon_from_msg, seconds_to_time, time_to_seconds
from sar_common.ros.node_main import run_node
from sar_common.ros.params import declare_dataclass
from sar_common.ros.state_msgs import pose_position_yaw


@dataclass(frozen=True)
class UavState:
    """A UAV's planar state at an epoch (map frame)."""

    x: float
    y: float
    yaw: float


def pose_state(msg: Any) -> UavState:
    """Position and yaw of a geometry_msgs/PoseStamped (rclpy's or rosbags'); ValueError if not finite."""
    (x, y, _), yaw = pose_position_yaw(msg.pose)
    if not all(math.isfinite(v) for v in (x, y, yaw)):
        raise ValueError(f"non-finite pose ({x}, {y}, yaw {yaw})")
    return UavState(float(x), float(y), float(yaw))


def route_to_path(route: np.ndarray, t: float, step: float) -> bytes:
    """The serialized nav_msgs/Path of (N, 3) rows x, y, heading in the map frame (z 0,
    orientation the heading's yaw); pose k stamped ``t + k * step`` (as seconds_to_time rounds)."""
    poses = [(x, y, 0.0, *frames.yaw_quaternion(heading)) for x, y, heading in np.asarray(route, dtype=float).reshape(-1, 3).tolist()]
    stamps = [int(round((t + k * step) * 1e9)) for k in range(len(poses))]
    return cdr.encode_path(int(round(t * 1e9)), names.MAP_FRAME, poses, stamps)


class LockstepPlanner(Node):
    """Base node: lockstep epochs, search area, per-UAV heading and route publishers."""

    node_name = ""
    planner_label = ""
    # The (config dataclass, prefix) pairs whose fields are this node's parameters.
    parameter_schemas: tuple[tuple[type, str], ...] = ((PlannerNodeConfig, ""),)

    def __init__(self, **kwargs) -> None:
        super().__init__(self.node_name, **kwargs)
        config: PlannerNodeConfig = declare_dataclass(self, PlannerNodeConfig)
        self.uav_ids = list(config.uav_ids)
        self.planning_period = config.planning_period
        self.route_horizon = config.route_horizon
        self.route_step = config.route_step
        self.lockstep = config.lockstep
        self.limits: dict[str, UavLimits] = {u: uav_limits(p) for u, p in zip(self.uav_ids, config.uav_presets)}
        if self.lockstep:
            self.gate: EpochGate[UavState] | FreeRunningEpochs[UavState] = EpochGate(self.uav_ids, self.planning_period)
        else:
            self.gate = FreeRunningEpochs(self.uav_ids, self.planning_period)
            self.create_timer(self.planning_period, self._on_planning_timer)
        # A one-shot timer, not a guard condition: rclpy's EventsExecutor has no guard conditions.
        self._plan_trigger = self.create_timer(0.0, self._on_plan_trigger, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._plan_trigger.cancel()
        self.area: BaseGeometry | None = None  # flight area minus no-fly zones
        self.flight_area: np.ndarray | None = None  # (N, 2) ENU, as received
        self.no_fly_zones: list[np.ndarray] = []
        self.zones: list[np.ndarray] = []           # search zones (where the prior is)
        self._waiting_logged = False
        # Subscriptions log an error when a publisher's QoS cannot match (nothing would arrive).
        self.qos_events = SubscriptionEventCallbacks(incompatible_qos=self._on_incompatible_qos)
        self._heading_pubs = {}
        self._route_pubs = {}
        for uav_id in self.uav_ids:
            # the pose, not the odometry: an epoch needs the state at its boundary only, and
            # the simulator sends the pose at the multiples of its pose_period, not every step
            self.create_subscription(  # raw: decoded by sar_common.cdr
                PoseStamped, names.uav_topic(uav_id, names.POSE),
                lambda data, u=uav_id: self._on_pose(u, data), qos.POSE, event_callbacks=self.qos_events,
                raw=True,
            )
            self._heading_pubs[uav_id] = self.create_publisher(
                HeadingReference, names.uav_topic(uav_id, names.REFERENCE_HEADING), qos.LATEST
            )
            self._route_pubs[uav_id] = self.create_publisher(Path, names.uav_topic(uav_id, names.REFERENCE_ROUTE), qos.LATEST)
        self.create_subscription(SearchArea, names.SEARCH_AREA, self._on_search_area, qos.LATCHED, event_callbacks=self.qos_events)

    # --- subclass interface ----------------------------------------------------------
    def ready(self) -> bool:
        """Whether the planner has what it needs to plan (logged once while it waits)."""
        raise NotImplementedError

    def waiting_for(self) -> str:
        raise NotImplementedError

    def plan(self, epoch: int, t: float, states: dict[str, UavState]) -> None:
        raise NotImplementedError

    def area_changed(self) -> None:
        """Hook: the search area (flight area, no-fly zones) changed."""

    # --- callbacks -------------------------------------------------------------------
    def _on_incompatible_qos(self, info: QoSRequestedIncompatibleQoSInfo) -> None:
        self.get_logger().error(
            f"incompatible QoS with a publisher (policy id {info.last_policy_kind}): messages will not arrive"
        )

    def _on_search_area(self, msg: SearchArea) -> None:
        try:
            flight_area = polygon_from_msg(msg.flight_area)
            no_fly = [polygon_from_msg(z) for z in msg.no_fly_zones]
            zones = [polygon_from_msg(z.polygon) for z in msg.zones]
            self.area = search_polygon(flight_area, no_fly)
        except ValueError as exc:
            self.get_logger().error(f"ignoring malformed search area: {exc}")
            return
        # The polygons as sent, for planners that lay out their own geometry (the lawnmower).
        self.flight_area, self.no_fly_zones, self.zones = flight_area, no_fly, zones
        self.get_logger().info(
            f"search area: {self.area.area / 1e6:.2f} km^2 flyable, {len(msg.no_fly_zones)} no-fly zone(s), "
            f"{len(zones)} search zone(s)"
        )
        self.area_changed()
        self.try_plan()

    def _on_pose(self, uav_id: str, data: bytes) -> None:
        try:
            msg = cdr.decode(data, cdr.POSE_STAMPED)
            state = pose_state(msg)
        except ValueError as exc:  # CdrDecodeError included
            self.get_logger().error(f"{uav_id}: ignoring pose: {exc}", throttle_duration_sec=5.0)
            return
        t = time_to_seconds(msg.header.stamp)
        missed = self.gate.missed_boundary(uav_id, t) if self.lockstep else None
        if missed is not None:
            self.get_logger().warning(
                f"{uav_id}: no pose at the epoch boundary t = {missed:g} s (pose at {t:g} s): the epochs "
                f"need one at every multiple of planning_period ({self.planning_period:g} s), so it must be a "
                "multiple of the simulator's pose_period (or this node joined late)", throttle_duration_sec=10.0)
        if self.gate.offer(uav_id, t, state) is not None:
            # Plan from the executor's next cycle, not from here: messages that arrived with
            # this pose (e.g. a camera capture the planner must account for) are taken
            # first, whatever order the executor serves the ready subscriptions in.
            self._plan_trigger.reset()

    def _on_plan_trigger(self) -> None:
        self._plan_trigger.cancel()
        self.try_plan()

    def _on_planning_timer(self) -> None:
        """Free running: a new epoch now from the latest pose of every UAV."""
        t = self.get_clock().now().nanoseconds * 1e-9
        if self.gate.tick(t) is not None:
            self.try_plan()
        elif not self._waiting_logged:
            self.get_logger().info("waiting for the pose of every UAV before planning", once=True)

    def try_plan(self) -> None:
        """Plan the latest complete epoch if it is not planned yet and the inputs are there."""
        epoch = self.gate.unplanned()
        if epoch is None:
            return
        if not self.ready():
            if not self._waiting_logged:
                self.get_logger().info(f"waiting for {self.waiting_for()} before planning")
                self._waiting_logged = True
            return
        self.gate.mark_planned(epoch)
        try:
            self.plan(epoch, self.gate.time_of(epoch), dict(self.gate.states))
        except (ValueError, RuntimeError) as exc:
            self.get_logger().error(f"planning epoch {epoch} failed: {exc}")

    # --- outputs ---------------------------------------------------------------------
    def publish_reference(
        self, uav_id: str, t: float, heading: float, gradient: tuple[float, float], route: np.ndarray
    ) -> None:
        ref = HeadingReference()
        ref.header.frame_id = names.MAP_FRAME
        ref.header.stamp = seconds_to_time(t)
        ref.uav_id = uav_id
        ref.heading = float(heading)
        ref.gradient = Vector3(x=float(gradient[0]), y=float(gradient[1]), z=0.0)
        ref.planner = self.planner_label
        self._heading_pubs[uav_id].publish(ref)
        self._route_pubs[uav_id].publish(route_to_path(route, t, self.route_step))

    def route_steps(self) -> int:
        return int(math.ceil(self.route_horizon / self.route_step - 1e-9))


def run(node_class: type[LockstepPlanner], args: list[str] | None = None) -> int:
    """Entry point body shared by the node classes of this package."""
    return run_node(node_class, node_class.node_name, args)
