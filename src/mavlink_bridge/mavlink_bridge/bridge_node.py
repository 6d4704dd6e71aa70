"""mavlink_bridge: one real (or MAVLink-simulated) aircraft behind the stack's topics.

One node per UAV: the controller's setpoints through the guard into MAVLink, the
autopilot's telemetry and camera reports out as the topics sim_uav publishes. Topics,
services, link loss, pre-arm checks and captures: the package README. The protocol is
:mod:`mavlink_bridge.session`, the frame maths :mod:`mavlink_bridge.frames`, the node's
bookkeeping :mod:`mavlink_bridge.bridge_state`, its status :mod:`mavlink_bridge.bridge_status`,
its services :mod:`mavlink_bridge.commands`, battery and fix :mod:`mavlink_bridge.telemetry_msgs`.
"""
from __future__ import annotations

import sys
import time
from functools import partial
from typing import Any, Callable

import rclpy
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, TwistStamped
from nav_msgs.msg import Odometry
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node
from sar_interfaces.msg import CameraCapture, RasterField, SearchArea
from sensor_msgs.msg import BatteryState, NavSatFix
from std_srvs.srv import SetBool, Trigger

from mavlink_bridge import bridge_state, bridge_status, captures, fence, frames, preflight, telemetry_msgs
from mavlink_bridge.clock_sync import PositionStamps, bracketed_offset
from mavlink_bridge.commands import OperatorCommands, Reply
from mavlink_bridge.dialect import Dialect
from mavlink_bridge.engage import EngageConfig, EngageSequence
from mavlink_bridge.engage_driver import EngageDriver, on_ground
from mavlink_bridge.node_config import BridgeConfig, complete_session_config
from mavlink_bridge.session import AutopilotSession, SessionConfig
from mavlink_bridge.setpoint_gate import NO_LIMITS, SetpointGate
from sar_common import frames as enu_frames
from sar_common import names, presets
from sar_common.ros import qos, state_msgs
from sar_common.ros.conversions import anchor_from_msg, polygon_from_msg, seconds_to_time, take_terrain
from sar_common.ros.node_main import run_node
from sar_common.ros.params import ParameterError, declare_dataclass

try:  # tf2_msgs is part of every ROS install but not of every wheel set
    from tf2_msgs.msg import TFMessage
except ImportError:  # pragma: no cover
    TFMessage = None


class MavlinkBridge(Node):
    parameter_schemas: tuple[tuple[type, str], ...] = (
        (BridgeConfig, ""), (SessionConfig, ""), (preflight.PreflightLimits, ""), (EngageConfig, ""))

    def __init__(self, **kwargs) -> None:
        super().__init__("mavlink_bridge", **kwargs)
        self._read_parameters()
        self._anchor = bridge_state.MapAnchor()
        self._counters = bridge_state.Counters()
        self._counts = self._counters.counts
        self._images = captures.ImageIndices()
        self._triggers = bridge_status.StatusTriggers()
        self._prearm = bridge_state.PrearmRecord()
        self._fence = fence.FenceKeeper(self._bridge.autopilot_fence, self._on_fence_done)
        self._base_link = names.uav_frame(self._uav, names.BASE_LINK)

        topic = lambda rel: names.uav_topic(self._uav, rel)  # noqa: E731
        self._odom_pub = self.create_publisher(Odometry, topic(names.ODOMETRY), qos.ODOMETRY)
        self._pose_pub = self.create_publisher(PoseStamped, topic(names.POSE), qos.POSE)
        self._fix_pub = self.create_publisher(NavSatFix, topic(names.GPS_FIX), qos.RELIABLE)
        self._battery_pub = self.create_publisher(BatteryState, topic(names.BATTERY), qos.RELIABLE)
        self._status_pub = self.create_publisher(DiagnosticStatus, topic(names.MAVLINK_STATUS), qos.RELIABLE)
        self._capture_pub = self.create_publisher(CameraCapture, topic(names.CAMERA_CAPTURE), qos.CAPTURES)
        self._tf_pub = None
        if self._bridge.publish_tf and TFMessage is not None:
            self._tf_pub = self.create_publisher(TFMessage, names.TF, qos.RELIABLE)
        self._msgs = state_msgs.StateMessages(self._base_link)
        self._fix = telemetry_msgs.new_fix(self._base_link)

        self.create_subscription(TwistStamped, topic(names.SETPOINT), self._on_setpoint, qos.RELIABLE)
        self.create_subscription(SearchArea, names.SEARCH_AREA, self._on_area, qos.LATCHED)
        self.create_subscription(RasterField, names.TERRAIN_ELEVATION, self._on_terrain, qos.LATCHED)

        b = self._bridge
        self._session = AutopilotSession.open(b.connection_url, self._config, self._on_session_event, b.baud)
        self._engage = EngageDriver(self._engage_sequence, self._session, self._preflight_ok, self._log)
        cmd = OperatorCommands(self._session, self._engage)
        services = MutuallyExclusiveCallbackGroup()
        for srv_type, name, call in ((SetBool, names.SRV_MAVLINK_ARM, lambda request: cmd.arm(request.data)),
                                     (Trigger, names.SRV_MAVLINK_LAND, lambda _: cmd.land()),
                                     (Trigger, names.SRV_MAVLINK_HOLD, lambda _: cmd.hold()),
                                     (Trigger, names.SRV_MAVLINK_RETURN, lambda _: cmd.return_to_launch()),
                                     (Trigger, names.SRV_MAVLINK_TAKEOFF, lambda _: cmd.takeoff()),
                                     (Trigger, names.SRV_MAVLINK_ENGAGE, lambda _: cmd.engage())):
            self.create_service(srv_type, topic(name), partial(self._serve, call), callback_group=services)
        self._session.add_message_callback(self._on_mavlink)
        self._session.start()
        self.create_timer(b.status_period, self._publish_status)
        self.get_logger().info(bridge_status.startup_text(b, self._config))

    # ------------------------------------------------------------------ parameters
    def _read_parameters(self) -> None:
        b = self._bridge = declare_dataclass(self, BridgeConfig)
        self._uav = b.uav_id
        try:
            cfg = self._config = complete_session_config(declare_dataclass(self, SessionConfig), b.signing_key_file)
        except ValueError as exc:
            raise ParameterError(str(exc)) from None
        self._gate = SetpointGate(presets.uav_limits(b.uav_preset), b.geofence_margin, b.guard_horizon,
                                  b.require_limits)
        self._preflight_limits = declare_dataclass(
            self, preflight.PreflightLimits, ardupilot_refresh=cfg.ardupilot_refresh,
            source_system=cfg.source_system, require_autopilot_fence=b.autopilot_fence)
        self._engage_sequence = EngageSequence(declare_dataclass(
            self, EngageConfig, auto_engage=b.auto_engage, engage_timeout=cfg.engage_timeout, uav=self._uav))
        self._stamps = PositionStamps(b.publish_rate)
        self._camera = b.camera

    # ------------------------------------------------------------------ inputs
    def _on_area(self, msg: SearchArea) -> None:
        try:
            anchor = anchor_from_msg(msg.anchor)
            flight_area = polygon_from_msg(msg.flight_area)
            zones = tuple(polygon_from_msg(zone) for zone in msg.no_fly_zones)
            self._gate.set_search_area(flight_area, msg.max_altitude, msg.min_height_above_terrain, zones)
        except ValueError as exc:
            self.get_logger().error(f"ignoring malformed search area: {exc}")
            return
        changed = self._anchor.set_search_area(anchor)
        self._fence.set_area(anchor, flight_area, zones, msg.max_altitude)
        if changed:
            self.get_logger().info(bridge_status.area_text(anchor, len(msg.flight_area.points), msg.max_altitude,
                                                           msg.min_height_above_terrain))

    def _on_terrain(self, msg: RasterField) -> None:
        take_terrain(msg, self._gate.set_terrain, self.get_logger())

    def _on_setpoint(self, msg: TwistStamped) -> None:
        self._counts["setpoints_received"] += 1
        lin = msg.twist.linear
        out = bridge_state.guard_setpoint(self._gate, msg.header.frame_id, self._base_link, (lin.x, lin.y, lin.z),
                                          msg.twist.angular.z, self._anchor.fresh_state(time.monotonic()))
        if out.drop:
            self._counts["bad_frame"] += out.bad_frame
            self._drop(out.drop)
            return
        for text in out.warnings:
            self.get_logger().warning(text)
        self._session.set_velocity_target(out.velocity_ned, out.yaw_rate_ned)
        self._counts["setpoints_forwarded"] += 1
        self._engage.trigger()

    def _drop(self, why: str, what: str = "setpoint dropped", counter: str = "setpoints_dropped") -> None:
        n = self._counters.drop(why, counter)
        if n is not None:
            self.get_logger().warning(f"{what} (#{n}): {why}")

    # ------------------------------------------------------------------ engagement
    def _preflight_ok(self) -> bool:
        """Run the pre-arm checks (reads the failsafe parameters); log and keep the reasons."""
        reasons = preflight.run_checks(self._session, self._preflight_limits, self._gate.ready, self._fence.state)
        note = self._prearm.record(reasons)
        if note is not None:
            self._log(*note)
        if not reasons:
            return True
        self._counts["prearm_refusals"] += 1
        self._publish_status()
        return False

    def _on_fence_done(self, level: str, text: str) -> None:
        self._log(level, text)
        self._publish_status()

    # ------------------------------------------------------------------ services
    def _serve(self, call: Callable[[Any], Reply], request: Any, response: Any) -> Any:
        response.success, response.message = call(request)
        return response

    # ------------------------------------------------------------------ telemetry out
    def _log(self, level: str, text: str) -> None:
        bridge_state.log_at(self.get_logger(), level, text)

    def _on_session_event(self, level: str, text: str) -> None:
        self._log(level, text)
        if self._triggers.on_event(level, text):
            self._publish_status()

    def _on_mavlink(self, msg) -> None:
        mtype = msg.get_type()
        if mtype == "GLOBAL_POSITION_INT":
            self._on_position()
        elif mtype == "CAMERA_IMAGE_CAPTURED":
            self._on_image(msg)
        elif mtype in ("BATTERY_STATUS", "SYS_STATUS"):
            self._publish_battery()
        elif mtype == "HOME_POSITION":
            if self._anchor.set_home(self._session.telemetry()):
                self.get_logger().warning(
                    "no search area yet: map anchored at the autopilot's HOME_POSITION until it arrives")
        elif mtype == "HEARTBEAT":
            if self._triggers.on_heartbeat(self._session.telemetry().armed, self._session.telemetry().mode):
                self._publish_status()

    def _on_position(self) -> None:
        geo, _ = self._anchor.frame()
        if geo is None:
            return
        t = self._session.telemetry()
        state = frames.enu_state(t, geo)
        if state is None:
            return
        now = time.monotonic()
        # stamped when the autopilot took the sample (its time_boot_ms), not on receipt
        received = t.global_time if t.global_time is not None else now
        taken, note = self._stamps.take(  # ROS - monotonic read in a bracket: a pause between reads is no offset
            t.time_boot_ms * 1e-3, received,
            lambda: bracketed_offset(lambda: self.get_clock().now().nanoseconds * 1e-9, time.monotonic))
        # the guard dead-reckons from when the sample was taken (the link's delay and any
        # stall of this thread included)
        self._anchor.set_state(state, now, self._stamps.last_taken)
        if note is not None:  # the stamps jumped (first sample, reboot, estimate far off)
            self._log(*note)
        if taken is None:
            return  # the same sample again (or an older one), or over publish_rate
        stamp = seconds_to_time(taken)
        msgs = self._msgs
        msgs.update(stamp, state.position, *frames.odometry_twist(state, self._bridge.orientation))
        self._odom_pub.publish(msgs.odometry)
        self._pose_pub.publish(msgs.pose)
        if self._tf_pub is not None:
            self._tf_pub.publish(TFMessage(transforms=[msgs.transform]))
        self._fix_pub.publish(telemetry_msgs.update_fix(self._fix, t, stamp))

    def _on_image(self, msg) -> None:
        """CAMERA_IMAGE_CAPTURED -> camera/capture."""
        geo, source = self._anchor.frame()
        got = captures.intake(self._images, msg, geo, source == bridge_state.SEARCH_AREA,
                              self._bridge.captures_in_flight_only and on_ground(self._session.telemetry()))
        if got.missed:
            self._counts["images_missed"] += got.missed
            self.get_logger().warning(got.missed_text)
        if got.rejected:
            return self._drop(got.rejected, "capture not published", "captures_dropped")
        if got.position is None:
            return  # a repeated report
        clock = self.get_clock()
        stamp = captures.capture_time(msg.time_utc, time.time(),
                                      clock.now().nanoseconds * 1e-9 if clock.ros_time_is_active else None)
        self._capture_pub.publish(state_msgs.camera_capture(
            seconds_to_time(stamp), self._uav, self._counts["captures_published"] + 1, got.position,
            enu_frames.camera_optical_orientation(got.yaw), self._camera))
        self._counts["captures_published"] += 1

    def _publish_battery(self) -> None:
        t = self._session.telemetry()
        self._battery_pub.publish(telemetry_msgs.battery_state(t, self.get_clock().now().to_msg(), self._base_link))

    def status(self) -> DiagnosticStatus:
        self._counts["launch_failures"] = self._engage.sequence.failures
        facts = bridge_status.BridgeFacts(self._anchor.frame()[1], self._gate, bool(self._config.signing_key),
                                          self._prearm.reasons, self._fence.state, self._config.gcs_url, self._counts)
        level, message, hardware_id, values = bridge_status.report(self._session, facts, NO_LIMITS)
        return DiagnosticStatus(level=bytes([level]), name=f"{self._uav}/mavlink_bridge", message=message,
                                hardware_id=hardware_id, values=[KeyValue(key=k, value=v) for k, v in values.items()])

    def _publish_status(self) -> None:
        self._fence.poll(self._session, frames.GeoFrame, self._session.dialect is Dialect.PX4)
        try:
            self._status_pub.publish(self.status())
        except Exception as exc:  # noqa: BLE001 - publishing during shutdown
            if rclpy.ok():
                self.get_logger().error(f"status publish failed: {exc!r}")

    def close(self) -> None:
        self._engage.abort("shutting down")
        self._session.close()


def main(args: list[str] | None = None) -> int:
    # Three threads: the MAVLink session's callbacks must not wait behind a setpoint check.
    return run_node(MavlinkBridge, "mavlink_bridge", args, executor_factory=lambda: MultiThreadedExecutor(num_threads=3))


if __name__ == "__main__":
    sys.exit(main())
