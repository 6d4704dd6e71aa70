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
from geometry_msgs.msg import PoseStamped, TransformStamped, TwistStamped
from nav_msgs.msg import Odometry
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node
from sar_interfaces.msg import CameraCapture, RasterField, SearchArea
from sensor_msgs.msg import BatteryState, NavSatFix, NavSatStatus
from std_srvs.srv import SetBool, Trigger

from mavlink_bridge import fence, frames, preflight
from mavlink_bridge.clock_sync import BootClockSync
from mavlink_bridge.dialect import Dialect, Mode
from mavlink_bridge.engage import EngageConfig, EngageSequence, Step, VehicleView
from mavlink_bridge.link import load_signing_key, mavlink
from mavlink_bridge.session import AutopilotSession, SessionConfig
from mavlink_bridge.setpoint_gate import NO_LIMITS, SetpointGate
from coverage_tracker.sensing import nadir_optical_quaternion
from sar_common import names, presets
from sar_common.geodesy import GeoAnchor
from sar_common.rate_limit import TokenBucket, should_log
from sar_common.ros import qos
from sar_common.ros.conversions import anchor_from_msg, polygon_from_msg, raster_from_msg, seconds_to_time
from sar_common.ros.node_main import run_node
from sar_common.ros.params import ParameterError, declare

try:  # tf2_msgs is part of every ROS install but not of every wheel set
    from tf2_msgs.msg import TFMessage
except ImportError:  # pragma: no cover
    TFMessage = None

STATE_MAX_AGE = 1.0      # [s] older telemetry is no position for the guard
CAPTURE_CLOCK_TOLERANCE = 10.0  # [s] an exposure time further from our clock is not trusted
ENGAGE_POLL = 0.02       # [s] between ticks of the engage sequence while it waits


class MavlinkBridge(Node):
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
                        "captures_dropped": 0, "images_missed": 0}
        self._last_image_index: int | None = None
        self._log_counts: dict[str, int] = {}
        self._last_status_key = None
        self._prearm_reasons: list[str] = []
        self._prearm_logged: list[str] = []
        self._counts["prearm_refusals"] = 0
        # autopilot geofence: the area it was made from, its state, the last attempt
        self._fence_area = None            # (anchor, flight_area, no_fly_zones, max_altitude)
        self._fence_key = None             # the area the autopilot's fence matches
        self._fence_state = "disabled" if not self._autopilot_fence else "waiting for the search area"
        self._fence_busy = False
        self._fence_last_try = -math.inf
        base = names.uav_frame(self._uav, names.BASE_LINK)
        self._base_link = base

        topic = lambda rel: names.uav_topic(self._uav, rel)  # noqa: E731
        self._odom_pub = self.create_publisher(Odometry, topic(names.ODOMETRY), qos.ODOMETRY)
        self._pose_pub = self.create_publisher(PoseStamped, topic(names.POSE), qos.RELIABLE)
        self._fix_pub = self.create_publisher(NavSatFix, topic(names.GPS_FIX), qos.RELIABLE)
        self._battery_pub = self.create_publisher(BatteryState, topic(names.BATTERY), qos.RELIABLE)
        self._status_pub = self.create_publisher(DiagnosticStatus, topic(names.MAVLINK_STATUS), qos.RELIABLE)
        self._capture_pub = self.create_publisher(CameraCapture, topic(names.CAMERA_CAPTURE), qos.CAPTURES)
        self._tf_pub = None
        if self._publish_tf and TFMessage is not None:
            self._tf_pub = self.create_publisher(TFMessage, names.TF, qos.RELIABLE)
        self._odom = Odometry()
        self._odom.header.frame_id = names.MAP_FRAME
        self._odom.child_frame_id = base
        self._fix = NavSatFix()
        self._fix.header.frame_id = base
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

        self._session = AutopilotSession.open(self._url, self._config, self._on_session_event, self._baud)
        self._session.add_message_callback(self._on_mavlink)
        self._session.start()
        self.create_timer(self._status_period, self._publish_status)
        self.get_logger().info(
            f"{self._uav}: MAVLink {self._url} (dialect {self._config.dialect}, signing "
            f"{'on' if self._config.signing_key else 'off'}), setpoints {self._config.setpoint_rate} Hz, "
            f"recovery '{self._config.recovery_policy}', auto_engage {self._auto_engage}")

    # ------------------------------------------------------------------ parameters
    def _read_parameters(self) -> None:
        self._uav = declare(self, "uav_id", "uav0", "UAV id (namespace of its topics)")
        try:
            names.uav_namespace(self._uav)
        except ValueError as exc:
            raise ParameterError(f"parameter 'uav_id': {exc}") from None
        self._url = declare(self, "connection_url", "udpin:0.0.0.0:14540",
                            "pymavlink URL: udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, serial:/dev/X:BAUD")
        self._baud = declare(self, "baud", 921600, "serial baud rate (URLs without one)", min_value=1200)
        uav_preset = declare(self, "uav_preset", "matrice_210_v2", "Table 2 limits for the guard",
                             choices=presets.uav_names())
        cfg = SessionConfig(
            source_system=declare(self, "source_system", 1, "our MAVLink system id", min_value=1, max_value=255),
            source_component=declare(self, "source_component", 191, "our component id (191 onboard computer)",
                                     min_value=1, max_value=255),
            heartbeat_type=declare(self, "heartbeat_type", "onboard", "our HEARTBEAT type",
                                   choices=["onboard", "gcs"]),
            target_system=declare(self, "target_system", 0, "autopilot system id (0: first heard)",
                                  min_value=0, max_value=255),
            target_component=declare(self, "target_component", 1, "autopilot component id (0: first heard)",
                                     min_value=0, max_value=255),
            dialect=declare(self, "dialect", "auto", "autopilot dialect", choices=["auto", "px4", "ardupilot"]),
            heartbeat_period=declare(self, "heartbeat_period", 1.0, "our heartbeat period [s]",
                                     min_value=0.05, max_value=5.0),
            heartbeat_timeout=declare(self, "heartbeat_timeout", 3.0, "autopilot lost after [s]",
                                      min_value=0.2, max_value=60.0),
            command_timeout=declare(self, "command_timeout", 1.0, "COMMAND_ACK wait per attempt [s]",
                                    min_value=0.05, max_value=30.0),
            command_retries=declare(self, "command_retries", 3, "command re-sends", min_value=0, max_value=20),
            setpoint_rate=declare(self, "setpoint_rate", 20.0, "setpoint stream rate [Hz]",
                                  min_value=10.0, max_value=100.0),
            setpoint_timeout=declare(self, "setpoint_timeout", 0.5,
                                     "stop streaming this long after the last ROS setpoint [s]",
                                     min_value=0.05, max_value=5.0),
            offboard_warmup=declare(self, "offboard_warmup", 1.0, "stream before requesting OFFBOARD [s]",
                                    min_value=0.1, max_value=10.0),
            ardupilot_refresh=declare(self, "ardupilot_refresh", 1.0, "ArduPilot target re-send period [s]",
                                      min_value=0.05, max_value=2.9),
            engage_timeout=declare(self, "engage_timeout", 10.0, "time to get into OFFBOARD [s]",
                                   min_value=1.0, max_value=120.0),
            recovery_policy=declare(self, "recovery_policy", "hold", "after the autopilot link comes back",
                                    choices=["hold", "return", "resume"]),
            telemetry_rate=declare(self, "telemetry_rate", 20.0, "position/attitude rate requested [Hz]",
                                   min_value=1.0, max_value=100.0),
            request_streams=declare(self, "request_streams", True, "SET_MESSAGE_INTERVAL at link-up"),
            offboard_attempts=declare(self, "offboard_attempts", 5, "OFFBOARD requests before giving up",
                                      min_value=1, max_value=50),
            offboard_backoff=declare(self, "offboard_backoff", 0.5, "wait after the first OFFBOARD refusal [s]",
                                     min_value=0.05, max_value=30.0),
            offboard_backoff_max=declare(self, "offboard_backoff_max", 4.0, "longest wait between requests [s]",
                                         min_value=0.05, max_value=60.0),
            position_timeout=declare(self, "position_timeout", 1.0,
                                     "position older than this while heartbeats continue: stale [s]",
                                     min_value=0.1, max_value=30.0),
            home_request_period=declare(self, "home_request_period", 2.0,
                                        "re-request HOME_POSITION until it arrives [s]", min_value=0.2, max_value=60.0),
            timesync_period=declare(self, "timesync_period", 1.0, "TIMESYNC request period [s] (0: none)",
                                    min_value=0.0, max_value=60.0),
            gcs_url=declare(self, "gcs_url", "", "second MAVLink endpoint forwarding the autopilot to a GCS ('' = none)"),
        )
        key_file = declare(self, "signing_key_file", "", "MAVLink 2 signing key file ('' = no signing)")
        if key_file:
            try:
                cfg.signing_key = load_signing_key(key_file)
            except (OSError, ValueError) as exc:
                raise ParameterError(f"parameter 'signing_key_file': {exc}") from None
        try:
            cfg.validate()
        except ValueError as exc:
            raise ParameterError(f"MAVLink parameters: {exc}") from None
        self._config = cfg
        margin = declare(self, "geofence_margin", 5.0, "geofence shrunk by [m]", min_value=0.0, max_value=1000.0)
        horizon = declare(self, "guard_horizon", 0.5, "guard look-ahead holding the setpoint [s]",
                          min_value=0.0, max_value=10.0)
        require = declare(self, "require_limits", True,
                          "forward no setpoint before the search area and terrain are known")
        self._gate = SetpointGate(presets.uav_limits(uav_preset), margin, horizon, require)
        self._auto_engage = declare(self, "auto_engage", True, "arm, take off and engage on the first setpoints")
        self._autopilot_fence = declare(self, "autopilot_fence", True,
                                        "upload the flight area and ceiling as the autopilot's geofence")
        self._preflight_limits = preflight.PreflightLimits(
            max_failsafe_delay=declare(self, "max_failsafe_delay", 5.0,
                                       "longest autopilot offboard/guided loss timeout accepted before arming [s]",
                                       min_value=0.1, max_value=60.0),
            ardupilot_refresh=cfg.ardupilot_refresh, source_system=cfg.source_system,
            require_autopilot_fence=self._autopilot_fence)
        self._engage = EngageSequence(EngageConfig(
            auto_engage=self._auto_engage,
            auto_takeoff=declare(self, "auto_takeoff", True, "take off first when on the ground"),
            takeoff_height=declare(self, "takeoff_height", 20.0, "take-off height above home [m]",
                                   min_value=1.0, max_value=500.0),
            takeoff_timeout=declare(self, "takeoff_timeout", 60.0, "take-off must end within [s]",
                                    min_value=1.0, max_value=600.0),
            engage_timeout=cfg.engage_timeout, uav=self._uav))
        self._engage_lock = threading.Lock()
        self._orientation = declare(self, "orientation", "yaw", "base_link: heading only (as sim_uav) or full",
                                    choices=["yaw", "full"])
        self._publish_tf = declare(self, "publish_tf", True, "publish map -> <uav>/base_link on /tf")
        rate = declare(self, "publish_rate", 20.0, "max odom/pose rate [Hz] (0: every position)",
                       min_value=0.0, max_value=200.0)
        # a token bucket, not "one period since the last": telemetry at about this rate
        # arrives with jitter, and the latter would pass only every other sample
        self._publish_limit = TokenBucket(rate) if rate > 0 else None
        self._clock_sync = BootClockSync()
        self._last_taken = -math.inf
        self._ros_minus_mono: float | None = None  # ROS clock - monotonic clock [s]
        self._status_period = declare(self, "status_period", 0.5, "mavlink/status period [s]",
                                      min_value=0.05, max_value=10.0)
        self._camera = presets.camera_spec(declare(
            self, "camera_preset", "zenmuse_x5s", "camera (Table 3) whose FOV and image size captures carry",
            choices=presets.camera_names()))
        self._captures_in_flight_only = declare(
            self, "captures_in_flight_only", True, "publish no capture taken on the ground (not a search image)")

    # ------------------------------------------------------------------ inputs
    def _on_area(self, msg: SearchArea) -> None:
        try:
            anchor = anchor_from_msg(msg.anchor)
            self._gate.set_search_area(polygon_from_msg(msg.flight_area), msg.max_altitude,
                                       msg.min_height_above_terrain,
                                       tuple(polygon_from_msg(zone) for zone in msg.no_fly_zones))
        except ValueError as exc:
            self.get_logger().error(f"ignoring malformed search area: {exc}")
            return
        with self._lock:
            changed = self._geo is None or self._geo.anchor != anchor
            self._geo = frames.GeoFrame(anchor)
            self._anchor_source = "search_area"
            self._fence_area = (anchor, polygon_from_msg(msg.flight_area),
                                tuple(polygon_from_msg(zone) for zone in msg.no_fly_zones), float(msg.max_altitude))
        if changed:
            self.get_logger().info(
                f"map anchored at the search area ({anchor.latitude:.7f}, {anchor.longitude:.7f}, "
                f"{anchor.altitude:.2f} m); geofence {len(msg.flight_area.points)} vertices, ceiling "
                f"{msg.max_altitude} m, h_min {msg.min_height_above_terrain} m")

    def _on_terrain(self, msg: RasterField) -> None:
        try:
            grid, values = raster_from_msg(msg)
            self._gate.set_terrain(grid, values)
        except ValueError as exc:
            self.get_logger().error(f"ignoring malformed terrain: {exc}")
            return
        self.get_logger().info(f"terrain {grid.width} x {grid.height} cells at {grid.resolution} m")

    def _fresh_state(self) -> frames.EnuState | None:
        with self._lock:
            if self._state is None or time.monotonic() - self._state_time > STATE_MAX_AGE:
                return None
            return self._state

    def _on_setpoint(self, msg: TwistStamped) -> None:
        self._counts["setpoints_received"] += 1
        lin, yaw_rate = msg.twist.linear, msg.twist.angular.z
        v = np.array([lin.x, lin.y, lin.z], dtype=float)
        state = self._fresh_state()
        frame = msg.header.frame_id
        if frame == self._base_link:
            if state is None:
                self._drop("base_link setpoint without a current heading")
                return
            c, s = math.cos(state.yaw), math.sin(state.yaw)
            v[0], v[1] = c * lin.x - s * lin.y, s * lin.x + c * lin.y
        elif frame not in ("", names.MAP_FRAME):
            self._counts["bad_frame"] += 1
            self._drop(f"setpoint in frame '{frame}' (expected '{names.MAP_FRAME}' or '{self._base_link}')")
            return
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
        self._maybe_launch()

    def _drop(self, why: str) -> None:
        self._counts["setpoints_dropped"] += 1
        n = self._log_counts[why] = self._log_counts.get(why, 0) + 1
        if should_log(n):
            self.get_logger().warning(f"setpoint dropped (#{n}): {why}")

    # ------------------------------------------------------------------ engagement
    def _vehicle_view(self) -> VehicleView:
        s = self._session
        t = s.telemetry()
        return VehicleView(
            link_up=s.link_up, dialect=s.dialect.value if s.dialect else None, armed=t.armed,
            on_ground=self._on_ground(), relative_altitude=t.relative_altitude, in_offboard=s.in_offboard,
            want_control=s.want_control, suspended=bool(s.suspended_reason), control_error=bool(s.control_error))

    def _maybe_launch(self) -> None:
        with self._engage_lock:
            started = self._engage.trigger(time.monotonic(), self._vehicle_view())
        if started:
            threading.Thread(target=self._drive_engage, name="mavlink-launch", daemon=True).start()

    def _on_ground(self) -> bool:
        t = self._session.telemetry()
        if t.landed_state:
            return t.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND
        return t.relative_altitude is not None and t.relative_altitude < 0.5

    def _drive_engage(self) -> str:
        """Run the arm / take-off / engage sequence to its end (blocking: the session's
        calls wait for the autopilot); its outcome."""
        while True:
            with self._engage_lock:
                step = self._engage.tick(time.monotonic(), self._vehicle_view())
                busy = self._engage.busy
                outcome = self._engage.outcome
                log = self._engage.drain_log()
            self._log_engage(log)
            if not busy:
                return outcome
            if step is None:
                time.sleep(ENGAGE_POLL)
                continue
            ok, detail = self._run_step(step)
            with self._engage_lock:
                self._engage.done(step, time.monotonic(), ok, detail)

    def _run_step(self, step: Step) -> tuple[bool, str]:
        s = self._session
        if step is Step.PREFLIGHT:
            return self._preflight_ok(), ""
        if step is Step.SET_GUIDED:
            s.set_mode(Mode.OFFBOARD)  # ArduPilot arms and takes off in GUIDED
            return True, ""
        if step is Step.ENGAGE:
            s.engage()
            return True, ""
        result = s.arm() if step is Step.ARM else s.takeoff(self._engage.config.takeoff_height)
        return result.accepted, result.describe()

    def _log_engage(self, entries: list[tuple[str, str]]) -> None:
        for level, text in entries:
            self._log(level, text)

    def _abort_engage(self, reason: str) -> None:
        with self._engage_lock:
            self._engage.abort(reason)
            log = self._engage.drain_log()
        self._log_engage(log)

    def _preflight_ok(self) -> bool:
        """Run the pre-arm checks (reads the failsafe parameters); log and keep the reasons."""
        s = self._session
        t = s.telemetry()
        dialect = s.dialect.value if s.dialect else "unknown"
        names_ = preflight.params_to_read(dialect, self._autopilot_fence) if s.dialect else ()
        params = s.read_params(names_) if names_ else {}
        reasons = preflight.check(preflight.PreflightInputs(
            dialect=dialect, home_known=s.home_known, gps_fix_type=t.gps_fix_type, satellites=t.satellites,
            sensors=t.sensors, guard_ready=self._gate.ready, autopilot_fence=self._fence_state,
            params=params), self._preflight_limits)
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

    # ------------------------------------------------------------------ autopilot geofence
    def _maybe_fence(self) -> None:
        """Start a fence upload when the area changed or the last one failed (5 s apart)."""
        if not self._autopilot_fence or self._fence_busy:
            return
        with self._lock:
            area = self._fence_area
        s = self._session
        if area is None or not s.link_up or s.dialect is None:
            return
        if not s.home_known:
            self._fence_state = "waiting for HOME_POSITION (the ceiling is relative to home)"
            return
        key = (area[0], area[1].tobytes(), tuple(z.tobytes() for z in area[2]), area[3])
        if key == self._fence_key:
            return
        now = time.monotonic()
        if now - self._fence_last_try < 5.0:
            return
        self._fence_busy = True
        self._fence_last_try = now
        threading.Thread(target=self._upload_fence, args=(area, key), name="mavlink-fence", daemon=True).start()

    def _upload_fence(self, area, key) -> None:
        s = self._session
        log = self.get_logger()
        try:
            anchor, flight_area, zones, max_altitude = area
            geo = frames.GeoFrame(anchor)

            def latlon(poly):
                return [geo.enu_to_global_int((float(x), float(y), 0.0))[:2] for x, y in poly]

            items = fence.fence_items(latlon(flight_area), [latlon(z) for z in zones])
            self._fence_state = "uploading"
            s.upload_fence(items)
            diff = fence.compare(items, s.download_fence())
            if diff:
                raise fence.FenceError("read back differs: " + "; ".join(diff[:3]))
            ceiling = fence.ceiling_above_home(anchor.altitude, max_altitude, s.telemetry().home_altitude)
            if ceiling is not None:
                name = "GF_MAX_VER_DIST" if s.dialect is Dialect.PX4 else "FENCE_ALT_MAX"
                got = s.set_param(name, ceiling)
                if got is None or abs(got - ceiling) > 0.01:
                    raise fence.FenceError(f"ceiling {name} = {ceiling:.2f} m: the autopilot reports {got}")
                if s.dialect is Dialect.ARDUPILOT and s.set_param("FENCE_ENABLE", 1, integer=True) != 1:
                    raise fence.FenceError("FENCE_ENABLE = 1 not confirmed")
            self._fence_key = key
            self._fence_state = "verified"
            log.info(f"autopilot geofence verified: {len(items)} vertices, ceiling "
                     f"{'none' if ceiling is None else f'{ceiling:.1f} m above home'}")
        except (fence.FenceError, ValueError) as exc:
            self._fence_state = f"failed: {exc}"
            log.error(f"autopilot geofence upload failed (retried in 5 s): {exc}")
        finally:
            self._fence_busy = False
            self._publish_status()

    # ------------------------------------------------------------------ services
    def _answer(self, response, result, what: str):
        response.success = bool(result.accepted) if hasattr(result, "accepted") else bool(result)
        response.message = result.describe() if hasattr(result, "describe") else what
        return response

    def _srv_arm(self, request, response):
        return self._answer(response, self._session.arm() if request.data else self._session.disarm(), "arm")

    def _srv_takeoff(self, _request, response):
        with self._engage_lock:
            started = self._engage.begin(time.monotonic(), takeoff_only=True)
            phase = self._engage.phase.value
        if not started:
            response.success = False
            response.message = f"the arm / take-off / engage sequence is running ({phase})"
            return response
        response.success = self._drive_engage() == "took_off"
        response.message = "took off" if response.success else "take-off failed (see log)"
        return response

    def _srv_land(self, _request, response):
        self._abort_engage("land commanded")
        return self._answer(response, self._session.land(), "land")

    def _srv_hold(self, _request, response):
        self._abort_engage("hold commanded")
        return self._answer(response, self._session.set_mode(Mode.HOLD), "hold")

    def _srv_return(self, _request, response):
        self._abort_engage("return commanded")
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
        taken = self._clock_sync.sample_time(t.time_boot_ms * 1e-3, received)
        why = self._clock_sync.take_step_reason()
        if why is not None:  # the stamps jumped (first sample, reboot, estimate far off)
            text = f"autopilot clock offset set to {self._clock_sync.offset:.6f} s: {why}"
            if self._clock_sync.steps == 1:  # one call site per severity (rclpy)
                self.get_logger().info(text)
            else:
                self.get_logger().warning(text)
        if taken <= self._last_taken:
            return  # the same sample again (or an older one): odometry stamps only go forward
        if self._publish_limit is not None and not self._publish_limit.allow(taken):
            return
        self._last_taken = taken
        stamp = seconds_to_time(taken + self._ros_offset())
        if self._orientation == "yaw":
            q = frames.quaternion_from_yaw(state.yaw)
            c, s = math.cos(state.yaw), math.sin(state.yaw)
            vx, vy, vz = state.velocity
            twist_lin = (c * vx + s * vy, -s * vx + c * vy, vz)
            twist_ang = (0.0, 0.0, state.yaw_rate)
        else:
            q = state.orientation
            rot = frames.rotation_from_quaternion(q)
            twist_lin = tuple(rot.T @ state.velocity)
            twist_ang = state.body_rates_flu
        odom = self._odom
        odom.header.stamp = stamp
        p = odom.pose.pose
        p.position.x, p.position.y, p.position.z = (float(c) for c in state.position)
        p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w = (float(c) for c in q)
        tw = odom.twist.twist
        tw.linear.x, tw.linear.y, tw.linear.z = (float(c) for c in twist_lin)
        tw.angular.x, tw.angular.y, tw.angular.z = (float(c) for c in twist_ang)
        self._odom_pub.publish(odom)
        pose = PoseStamped()
        pose.header.frame_id = names.MAP_FRAME
        pose.header.stamp = stamp
        pose.pose = p
        self._pose_pub.publish(pose)
        if self._tf_pub is not None:
            tf = TransformStamped()
            tf.header.frame_id = names.MAP_FRAME
            tf.header.stamp = stamp
            tf.child_frame_id = self._base_link
            tf.transform.translation.x, tf.transform.translation.y, tf.transform.translation.z = (
                p.position.x, p.position.y, p.position.z)
            tf.transform.rotation = p.orientation
            self._tf_pub.publish(TFMessage(transforms=[tf]))
        fix = self._fix
        fix.header.stamp = stamp
        fix.latitude, fix.longitude, fix.altitude = t.latitude, t.longitude, t.altitude_amsl
        # Without GPS_RAW_INT the position is the autopilot's estimate: call it a fix.
        no_fix = t.gps_fix_type is not None and t.gps_fix_type < mavlink.GPS_FIX_TYPE_2D_FIX
        fix.status.status = NavSatStatus.STATUS_NO_FIX if no_fix else NavSatStatus.STATUS_FIX
        self._fix_pub.publish(fix)

    def _ros_offset(self) -> float:
        """ROS clock minus monotonic clock, held fixed: reading both clocks per sample adds
        their read jitter to every stamp. Re-measured when it moved by more than 20 ms
        (a clock step, simulated time)."""
        measured = self.get_clock().now().nanoseconds * 1e-9 - time.monotonic()
        if self._ros_minus_mono is None or abs(measured - self._ros_minus_mono) > 0.02:
            self._ros_minus_mono = measured
        return self._ros_minus_mono

    def _drop_capture(self, why: str) -> None:
        self._counts["captures_dropped"] += 1
        n = self._log_counts[why] = self._log_counts.get(why, 0) + 1
        if should_log(n):
            self.get_logger().warning(f"capture not published (#{n}): {why}")

    def _on_image(self, msg) -> None:
        """CAMERA_IMAGE_CAPTURED -> camera/capture."""
        index = int(msg.image_index)
        if self._last_image_index is not None and index > self._last_image_index + 1:
            missed = index - self._last_image_index - 1
            self._counts["images_missed"] += missed
            self.get_logger().warning(f"{missed} image(s) before #{index} never reached the bridge: "
                                      "their coverage is not accounted")
        if self._last_image_index is not None and index <= self._last_image_index and index != 0:
            return  # a repeated message
        self._last_image_index = index
        with self._lock:
            geo, source = self._geo, self._anchor_source
        if geo is None or source != "search_area":
            self._drop_capture("no search area yet: the capture cannot be placed in map")
            return
        if msg.capture_result != 1:
            self._drop_capture(f"the autopilot reports image {index} failed")
            return
        if self._captures_in_flight_only and self._on_ground():
            self._drop_capture("taken on the ground")
            return
        try:
            position = geo.global_int_to_enu(msg.lat, msg.lon, msg.alt)
            yaw = frames.yaw_from_mavlink_quaternion(msg.q)
            if not np.all(np.isfinite(position)):
                raise ValueError(f"non-finite position {position.tolist()}")
        except ValueError as exc:
            self._drop_capture(f"malformed CAMERA_IMAGE_CAPTURED: {exc}")
            return
        now = time.time()
        exposure = msg.time_utc * 1e-6
        stamp = exposure if abs(exposure - now) <= CAPTURE_CLOCK_TOLERANCE else now
        if self.get_clock().ros_time_is_active:
            stamp = self.get_clock().now().nanoseconds * 1e-9  # sim time: no relation to UTC
        out = CameraCapture()
        out.header.stamp = seconds_to_time(stamp)
        out.header.frame_id = names.MAP_FRAME
        out.uav_id = self._uav
        out.sequence = self._counts["captures_published"] + 1
        p = out.camera_pose
        p.position.x, p.position.y, p.position.z = (float(c) for c in position)
        p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w = nadir_optical_quaternion(yaw)
        cam = self._camera
        out.camera_model = cam.name
        out.horizontal_fov = cam.horizontal_fov
        out.vertical_fov = cam.vertical_fov
        out.image_width = cam.image_width
        out.image_height = cam.image_height
        self._capture_pub.publish(out)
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
        msg = DiagnosticStatus()
        msg.name = f"{self._uav}/mavlink_bridge"
        msg.hardware_id = f"mavlink:{t.system_id}/{t.component_id}"
        stale = s.link_up and s.position_stale
        if not s.link_up:
            msg.level, msg.message = DiagnosticStatus.ERROR, "no heartbeat from the autopilot"
        elif s.control_error:
            msg.level, msg.message = DiagnosticStatus.ERROR, s.control_error
        elif stale:
            # heartbeat fine, position frozen: flying blind (ERROR) or not yet flying (WARN)
            msg.level = DiagnosticStatus.ERROR if s.want_control else DiagnosticStatus.WARN
            msg.message = f"position telemetry stale ({s.position_age():.1f} s) while the heartbeat continues"
        elif s.engage_note:
            msg.level, msg.message = DiagnosticStatus.WARN, f"entering offboard: {s.engage_note}"
        elif s.suspended_reason:
            msg.level, msg.message = DiagnosticStatus.WARN, f"not in control: {s.suspended_reason}"
        elif not self._gate.ready:
            msg.level, msg.message = DiagnosticStatus.WARN, "waiting for the search area and terrain"
        elif s.in_offboard and s.want_control:
            msg.level, msg.message = DiagnosticStatus.OK, "in control (offboard)"
        elif self._prearm_reasons and not t.armed:
            msg.level = DiagnosticStatus.WARN
            msg.message = "pre-arm checks fail: " + "; ".join(self._prearm_reasons)
        else:
            msg.level, msg.message = DiagnosticStatus.OK, f"link up, mode {t.mode.value}"
        ts = s.timesync
        values = {
            "link": "up" if s.link_up else "down",
            "dialect": s.dialect.value if s.dialect else "unknown",
            "armed": str(t.armed).lower(),
            "mode": t.mode.value,
            "custom_mode": str(t.custom_mode),
            "in_control": str(s.want_control and s.in_offboard).lower(),
            "streaming": str(s.streaming).lower(),
            "suspended_reason": s.suspended_reason,
            "heartbeat_age": f"{s.heartbeat_age():.3f}",
            "anchor_source": self._anchor_source or "none",
            "limits_ready": str(self._gate.ready).lower(),
            "guard_interventions": str(self._gate.total_interventions),
            "signing": "on" if self._config.signing_key else "off",
            "control_error": s.control_error,
            "prearm": "; ".join(self._prearm_reasons) if self._prearm_reasons else "ok",
            "home_known": str(s.home_known).lower(),
            "autopilot_fence": self._fence_state,
            "position_stale": str(bool(stale)).lower(),
            "position_age": f"{s.position_age():.3f}",
            "timesync_rtt_ms": "" if ts.rtt_ms is None else f"{ts.rtt_ms:.2f}",
            "timesync_offset_s": "" if ts.offset_s is None else f"{ts.offset_s:.6f}",
            "gcs": self._config.gcs_url or "none",
        }
        sig = s.signing_counters()  # pymavlink's own: badsig = packets whose signature failed
        values.update({"goodsig": str(sig["goodsig"]), "badsig": str(sig["badsig"]),
                       "signing_rejected": str(sig["rejected"])})
        self._counts["launch_failures"] = self._engage.failures
        values.update({k: str(v) for k, v in self._counts.items()})
        values.update({f"guard_{k}": str(v) for k, v in sorted(self._gate.counts.items()) if k != NO_LIMITS})
        values.update({k: str(v) for k, v in s.stats.items()})
        msg.values = [KeyValue(key=k, value=v) for k, v in values.items()]
        return msg

    def _publish_status(self) -> None:
        self._maybe_fence()
        try:
            self._status_pub.publish(self.status())
        except Exception as exc:  # noqa: BLE001 - publishing during shutdown
            if rclpy.ok():
                self.get_logger().error(f"status publish failed: {exc!r}")

    def close(self) -> None:
        self._abort_engage("shutting down")
        self._session.close()


def main(args: list[str] | None = None) -> int:
    # Three threads: the MAVLink session's callbacks must not wait behind a setpoint check.
    return run_node(MavlinkBridge, "mavlink_bridge", args, executor_factory=lambda: MultiThreadedExecutor(num_threads=3))


if __name__ == "__main__":
    sys.exit(main())
