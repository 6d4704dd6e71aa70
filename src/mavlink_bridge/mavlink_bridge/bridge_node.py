"""mavlink_bridge: one real (or MAVLink-simulated) aircraft behind the stack's topics.

One node per UAV. It turns the controller's setpoints into MAVLink and the autopilot's
telemetry into the topics sim_uav publishes, so every other node runs unchanged against
a real aircraft. The protocol lives in :mod:`mavlink_bridge.session`, the frame maths in
:mod:`mavlink_bridge.frames`, the safety check in :mod:`mavlink_bridge.setpoint_gate`.

Inputs (``/<uav_id>/...`` unless absolute):

- ``setpoint/velocity`` (TwistStamped): ENU velocity, ``angular.z`` yaw rate; frame
  ``map`` (or empty) or ``<uav>/base_link`` (rotated by the current yaw). Each one goes
  through the setpoint guard (geofence = SearchArea flight area and ceiling, minimum
  height above terrain) and is then streamed to the autopilot. Interventions are logged
  and counted in ``mavlink/status``;
- ``/search/area`` (SearchArea, latched): anchor of ``map``, geofence, limits;
- ``/terrain/elevation`` (RasterField, latched): map-frame terrain z.

Camera: each CAMERA_IMAGE_CAPTURED of the autopilot's camera trigger (PX4 ``camera_trigger``
+ ``camera_feedback``) becomes a ``camera/capture`` (sar_interfaces/CameraCapture) as
sim_uav publishes it: stamp = the exposure's UTC time (the receive time if that is not
plausible), position through the map anchor, the nadir optical frame from the attitude's
yaw (a gimbal holds the camera nadir), FOV and image size of the ``camera_preset``.
Sequences are the bridge's own (1, 2, ...) so the coverage node never sees a gap; images the
autopilot reports but the bridge never heard of are counted (``images_missed``). Captures
before the search area has anchored the map, and (``captures_in_flight_only``) those taken
on the ground, are not published.

Outputs: ``odom`` (Odometry: pose in ``map``, twist in ``<uav>/base_link``), ``pose``
(PoseStamped), ``/tf`` (``map -> <uav>/base_link``), ``gps/fix`` (NavSatFix, AMSL
altitude), ``battery`` (BatteryState), ``mavlink/status`` (DiagnosticStatus: link, armed,
mode, control, counters). ``orientation: yaw`` (default) makes ``base_link`` the
heading-only frame sim_uav uses; ``full`` gives the autopilot's attitude. Their stamp is
when the autopilot took the position (its ``time_boot_ms`` mapped to the local clock,
:mod:`mavlink_bridge.clock_sync`), so link delay and reader stalls do not bunch them.

Services (``/<uav_id>/mavlink/...``): ``arm`` (SetBool), ``takeoff``, ``land``, ``hold``,
``return``, ``engage`` (Trigger). With ``auto_engage`` the bridge arms, takes off to
``takeoff_height`` and enters OFFBOARD by itself once setpoints arrive; after a pilot
override or a link-loss recovery with policy hold/return it waits for ``engage``.

Link loss: the stream stops ``setpoint_timeout`` after the last ROS setpoint (the
autopilot's offboard failsafe then acts); a lost autopilot heartbeat is reported and
handled by ``recovery_policy`` (see the package README for the autopilot parameters).

Before arming by itself the bridge runs the pre-arm checks of
:mod:`mavlink_bridge.preflight` (home known, GPS, geofence loaded in the guard and in the
autopilot, the autopilot's failsafe parameters read back) and refuses with their reasons
in the log and in ``mavlink/status``. With ``autopilot_fence`` it uploads the flight area,
no-fly zones and ceiling as the autopilot's own geofence (:mod:`mavlink_bridge.fence`) and
reads them back. When the autopilot keeps refusing OFFBOARD the session gives up after
``offboard_attempts`` (status ERROR with the autopilot's answer) and the bridge does not
arm or engage again by itself until the ``engage`` service is called.
"""
from __future__ import annotations

import math
import sys
import threading
import time

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, TwistStamped
from nav_msgs.msg import Odometry
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node
from sar_interfaces.msg import CameraCapture, RasterField, SearchArea
from sensor_msgs.msg import BatteryState, NavSatFix, NavSatStatus
from std_srvs.srv import SetBool, Trigger

from mavlink_bridge import bridge_status, captures, fence, frames, preflight
from mavlink_bridge.clock_sync import HeldOffset, OdometryStamps
from mavlink_bridge.dialect import Dialect, Mode
from mavlink_bridge.engage import EngageConfig, EngageSequence
from mavlink_bridge.engage_driver import EngageDriver, on_ground
from mavlink_bridge.link import load_signing_key, mavlink
from mavlink_bridge.node_config import BridgeConfig
from mavlink_bridge.session import AutopilotSession, SessionConfig
from mavlink_bridge.setpoint_gate import NO_LIMITS, SetpointGate
from sar_common import frames as enu_frames
from sar_common import names, presets
from sar_common.geodesy import GeoAnchor
from sar_common.rate_limit import should_log
from sar_common.ros import qos, state_msgs
from sar_common.ros.conversions import anchor_from_msg, polygon_from_msg, seconds_to_time, take_terrain
from sar_common.ros.node_main import run_node
from sar_common.ros.params import ParameterError, declare_dataclass

try:  # tf2_msgs is part of every ROS install but not of every wheel set
    from tf2_msgs.msg import TFMessage
except ImportError:  # pragma: no cover
    TFMessage = None

STATE_MAX_AGE = 1.0      # [s] older telemetry is no position for the guard


class MavlinkBridge(Node):
    parameter_schemas: tuple[tuple[type, str], ...] = (
        (BridgeConfig, ""), (SessionConfig, ""), (preflight.PreflightLimits, ""), (EngageConfig, ""))

    def __init__(self, **kwargs) -> None:
        super().__init__("mavlink_bridge", **kwargs)
        self._read_parameters()
        self._lock = threading.Lock()
        self._geo: frames.GeoFrame | None = None
        self._anchor_source = ""
        self._state: frames.EnuState | None = None
        self._state_time = -math.inf
        self._last_setpoint = -math.inf
        self._counts = {"setpoints_received": 0, "setpoints_forwarded": 0, "setpoints_dropped": 0,
                        "bad_frame": 0, "launch_failures": 0, "captures_published": 0,
                        "captures_dropped": 0, "images_missed": 0, "prearm_refusals": 0}
        self._images = captures.ImageIndices()
        self._log_counts: dict[str, int] = {}
        self._last_status_key = None
        self._prearm_reasons: list[str] = []
        self._prearm_logged: list[str] = []
        self._fence = fence.FenceKeeper(self._bridge.autopilot_fence, self._on_fence_done)
        self._base_link = names.uav_frame(self._uav, names.BASE_LINK)

        topic = lambda rel: names.uav_topic(self._uav, rel)  # noqa: E731
        self._odom_pub = self.create_publisher(Odometry, topic(names.ODOMETRY), qos.ODOMETRY)
        self._pose_pub = self.create_publisher(PoseStamped, topic(names.POSE), qos.RELIABLE)
        self._fix_pub = self.create_publisher(NavSatFix, topic(names.GPS_FIX), qos.RELIABLE)
        self._battery_pub = self.create_publisher(BatteryState, topic(names.BATTERY), qos.RELIABLE)
        self._status_pub = self.create_publisher(DiagnosticStatus, topic(names.MAVLINK_STATUS), qos.RELIABLE)
        self._capture_pub = self.create_publisher(CameraCapture, topic(names.CAMERA_CAPTURE), qos.CAPTURES)
        self._tf_pub = None
        if self._bridge.publish_tf and TFMessage is not None:
            self._tf_pub = self.create_publisher(TFMessage, names.TF, qos.RELIABLE)
        self._msgs = state_msgs.StateMessages(self._base_link)
        self._fix = NavSatFix()
        self._fix.header.frame_id = self._base_link
        self._fix.status.service = NavSatStatus.SERVICE_GPS
        self._fix.position_covariance_type = NavSatFix.COVARIANCE_TYPE_UNKNOWN

        self.create_subscription(TwistStamped, topic(names.SETPOINT), self._on_setpoint, qos.RELIABLE)
        self.create_subscription(SearchArea, names.SEARCH_AREA, self._on_area, qos.LATCHED)
        self.create_subscription(RasterField, names.TERRAIN_ELEVATION, self._on_terrain, qos.LATCHED)

        services = MutuallyExclusiveCallbackGroup()
        self.create_service(SetBool, topic(names.SRV_MAVLINK_ARM), self._srv_arm, callback_group=services)
        for name, fn in ((names.SRV_MAVLINK_TAKEOFF, self._srv_takeoff), (names.SRV_MAVLINK_LAND, self._srv_land),
                         (names.SRV_MAVLINK_HOLD, self._srv_hold), (names.SRV_MAVLINK_RETURN, self._srv_return),
                         (names.SRV_MAVLINK_ENGAGE, self._srv_engage)):
            self.create_service(Trigger, topic(name), fn, callback_group=services)

        b = self._bridge
        self._session = AutopilotSession.open(b.connection_url, self._config, self._on_session_event, b.baud)
        self._engage = EngageDriver(self._engage_sequence, self._session, self._preflight_ok, self._log)
        self._session.add_message_callback(self._on_mavlink)
        self._session.start()
        self.create_timer(b.status_period, self._publish_status)
        self.get_logger().info(
            f"{self._uav}: MAVLink {b.connection_url} (dialect {self._config.dialect}, signing "
            f"{'on' if self._config.signing_key else 'off'}), setpoints {self._config.setpoint_rate} Hz, "
            f"recovery '{self._config.recovery_policy}', auto_engage {b.auto_engage}")

    # ------------------------------------------------------------------ parameters
    def _read_parameters(self) -> None:
        b = self._bridge = declare_dataclass(self, BridgeConfig)
        self._uav = b.uav_id
        cfg = declare_dataclass(self, SessionConfig)
        if b.signing_key_file:
            try:
                cfg.signing_key = load_signing_key(b.signing_key_file)
            except (OSError, ValueError) as exc:
                raise ParameterError(f"parameter 'signing_key_file': {exc}") from None
        try:
            cfg.validate()
        except ValueError as exc:
            raise ParameterError(f"MAVLink parameters: {exc}") from None
        self._config = cfg
        self._gate = SetpointGate(presets.uav_limits(b.uav_preset), b.geofence_margin, b.guard_horizon,
                                  b.require_limits)
        self._preflight_limits = declare_dataclass(
            self, preflight.PreflightLimits, ardupilot_refresh=cfg.ardupilot_refresh,
            source_system=cfg.source_system, require_autopilot_fence=b.autopilot_fence)
        self._engage_sequence = EngageSequence(declare_dataclass(
            self, EngageConfig, auto_engage=b.auto_engage, engage_timeout=cfg.engage_timeout, uav=self._uav))
        self._stamps = OdometryStamps(b.publish_rate)
        self._ros_minus_mono = HeldOffset()  # ROS clock - monotonic clock [s]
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
        with self._lock:
            changed = self._geo is None or self._geo.anchor != anchor
            self._geo = frames.GeoFrame(anchor)
            self._anchor_source = "search_area"
        self._fence.set_area(anchor, flight_area, zones, msg.max_altitude)
        if changed:
            self.get_logger().info(
                f"map anchored at the search area ({anchor.latitude:.7f}, {anchor.longitude:.7f}, "
                f"{anchor.altitude:.2f} m); geofence {len(msg.flight_area.points)} vertices, ceiling "
                f"{msg.max_altitude} m, h_min {msg.min_height_above_terrain} m")

    def _on_terrain(self, msg: RasterField) -> None:
        take_terrain(msg, self._gate.set_terrain, self.get_logger())

    def _fresh_state(self) -> frames.EnuState | None:
        with self._lock:
            if self._state is None or time.monotonic() - self._state_time > STATE_MAX_AGE:
                return None
            return self._state

    def _on_setpoint(self, msg: TwistStamped) -> None:
        self._counts["setpoints_received"] += 1
        lin, yaw_rate = msg.twist.linear, msg.twist.angular.z
        state = self._fresh_state()
        frame = msg.header.frame_id
        if frame == self._base_link and state is None:
            self._drop("base_link setpoint without a current heading")
            return
        try:
            vx, vy = enu_frames.setpoint_velocity_enu(frame, self._base_link, lin.x, lin.y,
                                                      state.yaw if state is not None else 0.0)
        except enu_frames.SetpointFrameError as exc:
            self._counts["bad_frame"] += 1
            self._drop(str(exc))
            return
        v = np.array([vx, vy, lin.z], dtype=float)
        position = state.position if state is not None else np.full(3, np.nan)
        result = self._gate.check(position, v, yaw_rate)
        if not result.forwarded:
            self._drop("no search area / terrain yet: not flying without geofence and terrain")
            return
        for kind in result.interventions:
            n = self._gate.counts[kind]
            if should_log(n):
                self.get_logger().warning(
                    f"guard '{kind}' (#{n}): setpoint {np.round(v, 2).tolist()} / {yaw_rate:.2f} -> "
                    f"{np.round(result.velocity, 2).tolist()} / {result.yaw_rate:.2f} at "
                    f"{np.round(position, 1).tolist()}")
        self._session.set_velocity_target(frames.enu_to_ned(result.velocity),
                                          frames.yaw_rate_enu_to_ned(result.yaw_rate))
        self._counts["setpoints_forwarded"] += 1
        self._last_setpoint = time.monotonic()
        self._engage.trigger()

    def _drop(self, why: str, what: str = "setpoint dropped", counter: str = "setpoints_dropped") -> None:
        self._counts[counter] += 1
        n = self._log_counts[why] = self._log_counts.get(why, 0) + 1
        if should_log(n):
            self.get_logger().warning(f"{what} (#{n}): {why}")

    # ------------------------------------------------------------------ engagement
    def _preflight_ok(self) -> bool:
        """Run the pre-arm checks (reads the failsafe parameters); log and keep the reasons."""
        reasons = preflight.run_checks(self._session, self._preflight_limits, self._gate.ready, self._fence.state)
        self._prearm_reasons = reasons
        if not reasons:
            if self._prearm_logged:
                self.get_logger().info("pre-arm checks pass")
            self._prearm_logged = []
            return True
        self._counts["prearm_refusals"] += 1
        if reasons != self._prearm_logged:  # log each new set of reasons once
            self._prearm_logged = reasons
            self.get_logger().warning("not arming, pre-arm checks fail: " + "; ".join(reasons))
        self._publish_status()
        return False

    def _on_fence_done(self, level: str, text: str) -> None:
        self._log(level, text)
        self._publish_status()

    # ------------------------------------------------------------------ services
    def _answer(self, response, result, what: str):
        response.success = bool(result.accepted) if hasattr(result, "accepted") else bool(result)
        response.message = result.describe() if hasattr(result, "describe") else what
        return response

    def _srv_arm(self, request, response):
        return self._answer(response, self._session.arm() if request.data else self._session.disarm(), "arm")

    def _srv_takeoff(self, _request, response):
        started, phase = self._engage.begin_takeoff()
        if not started:
            response.success = False
            response.message = f"the arm / take-off / engage sequence is running ({phase})"
            return response
        response.success = self._engage.drive() == "took_off"
        response.message = "took off" if response.success else "take-off failed (see log)"
        return response

    def _srv_land(self, _request, response):
        self._engage.abort("land commanded")
        return self._answer(response, self._session.land(), "land")

    def _srv_hold(self, _request, response):
        self._engage.abort("hold commanded")
        return self._answer(response, self._session.set_mode(Mode.HOLD), "hold")

    def _srv_return(self, _request, response):
        self._engage.abort("return commanded")
        return self._answer(response, self._session.return_to_launch(), "return")

    def _srv_engage(self, _request, response):
        ok = self._session.start_offboard()
        response.success = ok
        response.message = "in offboard" if ok else "could not enter offboard (is the stack sending setpoints?)"
        return response

    # ------------------------------------------------------------------ telemetry out
    def _log(self, level: str, text: str) -> None:
        """Log at level error | warn | info. One call site per severity: rclpy refuses a
        call site whose severity changes ("Logger severity cannot be changed between calls")."""
        log = self.get_logger()
        if level == "error":
            log.error(text)
        elif level == "warn":
            log.warning(text)
        else:
            log.info(text)

    def _on_session_event(self, level: str, text: str) -> None:
        self._log(level, text)
        if level != "info" or "mode" in text or "back" in text:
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
            with self._lock:
                if self._geo is None:
                    t = self._session.telemetry()
                    self._geo = frames.GeoFrame(GeoAnchor(t.home_latitude, t.home_longitude, t.home_altitude))
                    self._anchor_source = "home_position"
                    self.get_logger().warning(
                        "no search area yet: map anchored at the autopilot's HOME_POSITION until it arrives")
        elif mtype == "HEARTBEAT":
            key = (self._session.telemetry().armed, self._session.telemetry().mode)
            if key != self._last_status_key:
                self._last_status_key = key
                self._publish_status()

    def _on_position(self) -> None:
        with self._lock:
            geo = self._geo
        if geo is None:
            return
        t = self._session.telemetry()
        state = frames.enu_state(t, geo)
        if state is None:
            return
        now = time.monotonic()
        with self._lock:
            self._state, self._state_time = state, now
        # stamped when the autopilot took the sample (its time_boot_ms), not on receipt
        received = t.global_time if t.global_time is not None else now
        taken = self._stamps.take(t.time_boot_ms * 1e-3, received)
        sync = self._stamps.sync
        why = sync.take_step_reason()
        if why is not None:  # the stamps jumped (first sample, reboot, estimate far off)
            text = f"autopilot clock offset set to {sync.offset:.6f} s: {why}"
            if sync.steps == 1:  # one call site per severity (rclpy)
                self.get_logger().info(text)
            else:
                self.get_logger().warning(text)
        if taken is None:
            return  # the same sample again (or an older one), or over publish_rate
        ros_minus_mono = self._ros_minus_mono.update(self.get_clock().now().nanoseconds * 1e-9 - time.monotonic())
        stamp = seconds_to_time(taken + ros_minus_mono)
        msgs = self._msgs
        msgs.update(stamp, state.position, *frames.odometry_twist(state, self._bridge.orientation))
        self._odom_pub.publish(msgs.odometry)
        self._pose_pub.publish(msgs.pose)
        if self._tf_pub is not None:
            self._tf_pub.publish(TFMessage(transforms=[msgs.transform]))
        fix = self._fix
        fix.header.stamp = stamp
        fix.latitude, fix.longitude, fix.altitude = t.latitude, t.longitude, t.altitude_amsl
        # Without GPS_RAW_INT the position is the autopilot's estimate: call it a fix.
        no_fix = t.gps_fix_type is not None and t.gps_fix_type < mavlink.GPS_FIX_TYPE_2D_FIX
        fix.status.status = NavSatStatus.STATUS_NO_FIX if no_fix else NavSatStatus.STATUS_FIX
        self._fix_pub.publish(fix)

    def _on_image(self, msg) -> None:
        """CAMERA_IMAGE_CAPTURED -> camera/capture."""
        index = int(msg.image_index)
        new, missed = self._images.admit(index)
        if missed:
            self._counts["images_missed"] += missed
            self.get_logger().warning(f"{missed} image(s) before #{index} never reached the bridge: "
                                      "their coverage is not accounted")
        if not new:
            return
        with self._lock:
            geo, source = self._geo, self._anchor_source
        drop = lambda why: self._drop(why, "capture not published", "captures_dropped")  # noqa: E731
        if geo is None or source != "search_area":
            return drop("no search area yet: the capture cannot be placed in map")
        if msg.capture_result != 1:
            return drop(f"the autopilot reports image {index} failed")
        if self._bridge.captures_in_flight_only and on_ground(self._session.telemetry()):
            return drop("taken on the ground")
        try:
            position, yaw = captures.placement(msg, geo)
        except ValueError as exc:
            return drop(f"malformed CAMERA_IMAGE_CAPTURED: {exc}")
        stamp = captures.exposure_time(msg.time_utc, time.time())
        if self.get_clock().ros_time_is_active:
            stamp = self.get_clock().now().nanoseconds * 1e-9  # sim time: no relation to UTC
        self._capture_pub.publish(state_msgs.camera_capture(
            seconds_to_time(stamp), self._uav, self._counts["captures_published"] + 1, position,
            enu_frames.camera_optical_orientation(yaw), self._camera))
        self._counts["captures_published"] += 1

    def _publish_battery(self) -> None:
        t = self._session.telemetry()
        msg = BatteryState()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.header.frame_id = self._base_link
        nan = float("nan")
        msg.voltage = float(t.battery_voltage) if t.battery_voltage is not None else nan
        # BatteryState: current is negative while discharging.
        msg.current = -float(t.battery_current) if t.battery_current is not None else nan
        msg.percentage = float(t.battery_remaining) if t.battery_remaining is not None else nan
        msg.charge = msg.capacity = msg.design_capacity = nan
        msg.temperature = nan
        msg.power_supply_status = BatteryState.POWER_SUPPLY_STATUS_DISCHARGING
        msg.power_supply_technology = BatteryState.POWER_SUPPLY_TECHNOLOGY_LIPO
        msg.present = t.battery_voltage is not None
        self._battery_pub.publish(msg)

    def status(self) -> DiagnosticStatus:
        s = self._session
        t = s.telemetry()
        self._counts["launch_failures"] = self._engage.sequence.failures
        facts = bridge_status.BridgeFacts(self._anchor_source, self._gate, bool(self._config.signing_key),
                                          self._prearm_reasons, self._fence.state, self._config.gcs_url, self._counts)
        level, message = bridge_status.summary(s, t, facts)
        values = bridge_status.values(s, t, facts, NO_LIMITS)
        return DiagnosticStatus(level=bytes([level]), name=f"{self._uav}/mavlink_bridge", message=message,
                                hardware_id=f"mavlink:{t.system_id}/{t.component_id}",
                                values=[KeyValue(key=k, value=v) for k, v in values.items()])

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
