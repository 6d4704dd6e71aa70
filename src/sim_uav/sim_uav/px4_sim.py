"""A PX4-like MAVLink autopilot around the stack's point-mass multirotor.

Not PX4: it reproduces the parts of PX4's behaviour the bridge (and MAVSDK, MAVProxy)
rely on, so missions can be flown with the bridge in the loop and the bridge's corner
cases can be tested without a PX4 SITL binary:

- HEARTBEAT (MAV_AUTOPILOT_PX4, PX4 custom modes), GLOBAL_POSITION_INT,
  LOCAL_POSITION_NED (origin = home), ATTITUDE, HOME_POSITION, EXTENDED_SYS_STATE,
  SYS_STATUS, BATTERY_STATUS, GPS_RAW_INT streamed; SET_MESSAGE_INTERVAL and
  REQUEST_MESSAGE honoured; AUTOPILOT_VERSION; a small PARAM protocol;
- COMMAND_LONG / COMMAND_INT with COMMAND_ACK: arm/disarm, take-off (AUTO.TAKEOFF,
  AMSL altitude), land, return, DO_SET_MODE;
- OFFBOARD (and arming in OFFBOARD) accepted once a setpoint arrived within COM_OF_LOSS_T,
  as PX4 does: MAVSDK sends one setpoint, then ``offboard.start()``, then streams; in
  OFFBOARD, a stream gap of COM_OF_LOSS_T triggers the offboard-loss failsafe
  COM_OBL_RC_ACT (0-2, 5: hold, 3: return, 4: land);
- SYS_STATUS with the pre-arm check bit (MAVSDK's ``is_armable``), GPS healthy;
- TIMESYNC requests answered (tc1 = boot time [ns]);
- a geofence over the mission protocol (MAV_MISSION_TYPE_FENCE: polygon inclusion and
  exclusion vertices, upload and download) and the ceiling ``GF_MAX_VER_DIST`` [m above
  home, 0: none]; a breach while flying triggers ``GF_ACTION`` (1 warning, 2 hold,
  3 return, 4/5 land);
- routing between its links as PX4's MAVLink forwarding does: a packet received on one
  link that is not addressed to the simulator alone goes out unchanged on the others;
- positions (GLOBAL_POSITION_INT, LOCAL_POSITION_NED, ATTITUDE) stamped with the time of
  the physics step they come from, not the time they are sent;
- SET_POSITION_TARGET_LOCAL_NED (MAV_FRAME_LOCAL_NED) and SET_POSITION_TARGET_GLOBAL_INT
  (MAV_FRAME_GLOBAL_INT, AMSL) with velocity and/or position type masks and yaw/yaw rate;
- optional MAVLink 2 signing (unsigned or wrongly signed packets are dropped);
- link-loss injection for tests (:meth:`VehicleSim.set_link`);
- a time-based camera trigger as PX4's ``camera_trigger`` + ``camera_feedback`` give it
  (``TRIG_MODE`` 2 = time based, always on; ``TRIG_INTERVAL`` [ms]): per image a
  CAMERA_TRIGGER (time, sequence) and a CAMERA_IMAGE_CAPTURED (position AMSL, relative
  altitude, attitude quaternion NED, image index from 0, UTC time of exposure).

The ground is flat at the home altitude, or a terrain raster (``--terrain FILE``,
:mod:`mavlink_bridge.ground`; -inf where it has no data). Kinematics: :func:`sim_uav.kinematics.step`
with the Table 2 limits of a UAV preset.

Run: ``mavlink_vehicle_sim --listen udpin:127.0.0.1:14600 [--listen ...]``.
"""
from __future__ import annotations

import argparse
import math
import os
import select
import signal
import sys
import threading
import time
from dataclasses import dataclass
from typing import Callable

os.environ.setdefault("MAVLINK20", "1")
from mavlink_bridge import fence, frames  # noqa: E402
from mavlink_bridge.ground import load_terrain  # noqa: E402
from mavlink_bridge.dialect import (  # noqa: E402
    PX4_MAIN_AUTO,
    PX4_MAIN_OFFBOARD,
    PX4_MIN_STREAM_RATE,
    px4_custom_mode,
    px4_int_from_wire,
    px4_int_to_wire,
)
from mavlink_bridge.link import load_signing_key, mavlink, mavutil  # noqa: E402
from sar_common.geodesy import PAPER_HOME, GeoAnchor  # noqa: E402
from sar_common.presets import camera_spec, uav_limits  # noqa: E402
from sim_uav.kinematics import Setpoint, VehicleState, step, wrap_angle  # noqa: E402

# PX4 main / AUTO sub modes used here.
MAIN_MANUAL, MAIN_ALTCTL, MAIN_POSCTL = 1, 2, 3
SUB_READY, SUB_TAKEOFF, SUB_LOITER, SUB_MISSION, SUB_RTL, SUB_LAND = 1, 2, 3, 4, 5, 6
GRAVITY = 9.81
ON_GROUND_Z = 0.05             # [m] above the ground: landed

# Parameters (PX4 names); ints are sent bytewise-encoded like PX4 does.
DEFAULT_PARAMS: dict[str, float | int] = {
    "COM_OF_LOSS_T": 1.0,      # [s] offboard stream loss before the failsafe
    "COM_OBL_RC_ACT": 0,       # 0 position (no RC here: hold), 3 return, 4 land, 5 hold
    "MIS_TAKEOFF_ALT": 2.5,    # [m] default take-off height above home
    "MPC_TKO_SPEED": 1.5,      # [m/s]
    "MPC_LAND_SPEED": 0.7,     # [m/s]
    "MPC_XY_CRUISE": 5.0,      # [m/s] for return
    "RTL_RETURN_ALT": 30.0,    # [m] above home
    "COM_DISARM_LAND": 2.0,    # [s] on the ground before auto-disarm
    "COM_DISARM_PRFLT": 10.0,  # [s] armed without take-off before auto-disarm (<= 0: off)
    "TRIG_MODE": 0,            # camera trigger: 0 off, 2 time based, always on
    "TRIG_INTERVAL": 2000.0,   # [ms] between images in time-based mode
    "GF_ACTION": 2,            # geofence breach: 0 none, 1 warning, 2 hold, 3 return, 4 terminate, 5 land
    "GF_MAX_VER_DIST": 0.0,    # [m] ceiling above home (0: none)
}
INT_PARAMS = {"COM_OBL_RC_ACT", "TRIG_MODE", "GF_ACTION"}


@dataclass
class _Stream:
    period: float      # [s]; <= 0: off
    next_time: float = 0.0


class _Link:
    def __init__(self, url: str, conn) -> None:
        self.url = url
        self.conn = conn
        self.peers = 0      # udpin: clients heard so far


class VehicleSim:
    """The simulated autopilot; :meth:`run` in the calling thread or :meth:`start`."""

    def __init__(
        self,
        endpoints: list[str],
        home: GeoAnchor = PAPER_HOME,
        uav: str = "matrice_210_v2",
        system_id: int = 1,
        component_id: int = 1,
        physics_rate: float = 50.0,
        telemetry_rate: float = 50.0,
        tau: float = 0.4,
        start_height: float = 0.0,
        params: dict[str, float] | None = None,
        signing_key: bytes | None = None,
        heartbeat_rate: float = 1.0,
        clock=time.monotonic,
        ground: Callable[[float, float], float] | None = None,
    ) -> None:
        if not endpoints:
            raise ValueError("the simulator needs at least one MAVLink endpoint")
        if not (physics_rate > 0 and telemetry_rate > 0 and tau > 0 and heartbeat_rate > 0 and start_height >= 0):
            raise ValueError("physics_rate, telemetry_rate, heartbeat_rate, tau must be positive; start_height >= 0")
        self.home = home
        self.geo = frames.GeoFrame(home)
        self.limits = uav_limits(uav)
        self.system_id = system_id
        self.component_id = component_id
        self.dt = 1.0 / physics_rate
        self.tau = tau
        self.params: dict[str, float | int] = dict(DEFAULT_PARAMS)
        for name, value in (params or {}).items():
            if name not in self.params:
                raise ValueError(f"unknown simulator parameter {name}; known: {', '.join(self.params)}")
            self.params[name] = int(value) if name in INT_PARAMS else float(value)
        self._clock = clock
        self._t0 = clock()
        self._ground = ground  # (x, y) ENU of home -> ground z [m]; None: flat at 0
        self.links: list[_Link] = []
        for url in endpoints:
            conn = mavutil.mavlink_connection(
                url, source_system=system_id, source_component=component_id, robust_parsing=True
            )
            if signing_key is not None:
                conn.setup_signing(signing_key, sign_outgoing=True, allow_unsigned_callback=self._reject_unsigned)
            self.links.append(_Link(url, conn))
        self.lock = threading.RLock()
        self.state = VehicleState(z=start_height)
        self.armed = start_height > 0
        self.main_mode, self.sub_mode = PX4_MAIN_AUTO, SUB_LOITER
        self.hold_point = (0.0, 0.0, start_height)
        self.takeoff_z = start_height
        self.in_air = start_height > ON_GROUND_Z
        self.landed_since: float | None = None if self.in_air else clock()
        self.armed_at = clock()
        self.flight_time = 0.0
        self.accel = (0.0, 0.0, 0.0)
        # offboard setpoint stream
        self.sp_kind = ""                    # "" | "velocity" | "position" | "position_velocity"
        self.sp_pos_enu = (0.0, 0.0, 0.0)
        self.sp_vel_enu = (0.0, 0.0, 0.0)
        self.sp_yaw_enu: float | None = None
        self.sp_yaw_rate_enu = 0.0
        self.sp_last: float | None = None
        self.sp_stream_start: float | None = None
        self.counters = {
            "setpoints": 0, "setpoints_invalid": 0, "commands": 0, "offboard_rejected": 0,
            "offboard_failsafes": 0, "unsigned_rejected": 0, "bad_packets": 0, "rx_dropped": 0,
            "forwarded": 0, "fence_breaches": 0, "timesync_answered": 0,
        }
        self.failsafe_log: list[str] = []
        # camera trigger: images taken so far and the boot time [s] of the next one
        self.images_taken = 0
        self._next_trigger: float | None = None
        self.rx_enabled = True
        self.tx_enabled = True
        self.state_time = clock()            # the clock time the state describes
        # geofence: items as uploaded, inclusion / exclusion polygons in ENU, breach state
        self.fence_items: list[fence.FenceItem] = []
        self.fence_inclusions: list[list[tuple[float, float]]] = []
        self.fence_exclusions: list[list[tuple[float, float]]] = []
        self.fence_breached = False
        self._fence_rx: dict[int, list] = {}  # id(link) -> items being received
        rate = min(telemetry_rate, physics_rate)
        now = clock()
        self.streams: dict[int, _Stream] = {
            mavlink.MAVLINK_MSG_ID_HEARTBEAT: _Stream(1.0 / heartbeat_rate, now),
            # LOCAL_POSITION_NED first: a receiver pairing it with the GLOBAL_POSITION_INT of
            # the same step (same time_boot_ms) has both when the latter arrives
            mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: _Stream(1.0 / rate, now),
            mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: _Stream(1.0 / rate, now),
            mavlink.MAVLINK_MSG_ID_ATTITUDE: _Stream(1.0 / rate, now),
            mavlink.MAVLINK_MSG_ID_HOME_POSITION: _Stream(2.0, now),
            mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: _Stream(0.5, now),
            mavlink.MAVLINK_MSG_ID_SYS_STATUS: _Stream(1.0, now),
            mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: _Stream(1.0, now),
            mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: _Stream(0.5, now),
        }
        self._max_rate = physics_rate
        self._beat_key = (self.armed, self.main_mode, self.sub_mode)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # --- lifetime ------------------------------------------------------------------
    def start(self) -> "VehicleSim":
        self._thread = threading.Thread(target=self.run, name="vehicle-sim", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        for link in self.links:
            try:
                link.conn.close()
            except OSError:
                pass

    def __enter__(self) -> "VehicleSim":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def set_link(self, tx: bool = True, rx: bool = True) -> None:
        """Link-loss injection: with ``tx`` off nothing is sent (heartbeat included);
        with ``rx`` off everything received is dropped."""
        with self.lock:
            self.tx_enabled = tx
            self.rx_enabled = rx

    def set_param(self, name: str, value: float) -> None:
        with self.lock:
            if name not in self.params:
                raise KeyError(name)
            self.params[name] = int(value) if name in INT_PARAMS else float(value)

    @property
    def mode_name(self) -> str:
        if self.main_mode == PX4_MAIN_OFFBOARD:
            return "OFFBOARD"
        if self.main_mode == PX4_MAIN_AUTO:
            return {SUB_READY: "AUTO.READY", SUB_TAKEOFF: "AUTO.TAKEOFF", SUB_LOITER: "AUTO.LOITER",
                    SUB_RTL: "AUTO.RTL", SUB_LAND: "AUTO.LAND"}.get(self.sub_mode, f"AUTO.{self.sub_mode}")
        return {MAIN_MANUAL: "MANUAL", MAIN_ALTCTL: "ALTCTL", MAIN_POSCTL: "POSCTL"}.get(self.main_mode, str(self.main_mode))

    def now(self) -> float:
        return self._clock() - self._t0

    # --- main loop ------------------------------------------------------------------
    def _grid(self, now: float) -> float:
        """The next physics time on the grid t0 + k dt (whole milliseconds of boot time)."""
        return self._t0 + math.ceil((now - self._t0) / self.dt - 1e-9) * self.dt

    def run(self) -> None:
        next_step = self._grid(self._clock())
        while not self._stop.is_set():
            now = self._clock()
            fds = [link.conn.fd for link in self.links if getattr(link.conn, "fd", None) is not None]
            timeout = max(0.0, min(next_step - now, 0.05))
            try:
                if fds:
                    select.select(fds, [], [], timeout)
                else:
                    time.sleep(timeout)
            except (OSError, ValueError):
                if self._stop.is_set():
                    return
                time.sleep(timeout)
            for link in self.links:
                self._drain(link)
            now = self._clock()
            if now - next_step > 0.5:  # fell far behind (suspended): do not replay it all
                next_step = self._grid(now)
            while now >= next_step:
                with self.lock:
                    self._physics(next_step)
                next_step += self.dt
            key = (self.armed, self.main_mode, self.sub_mode)
            if key != self._beat_key:  # arming / mode change: tell the peers at once
                self._beat_key = key
                self.streams[mavlink.MAVLINK_MSG_ID_HEARTBEAT].next_time = now
            self._send_streams(now)

    def _drain(self, link: _Link) -> None:
        for _ in range(500):
            try:
                msg = link.conn.recv_msg()
            except (OSError, mavlink.MAVError):
                self.counters["bad_packets"] += 1
                return
            if msg is None:
                return
            if msg.get_type() == "BAD_DATA":
                self.counters["bad_packets"] += 1
                continue
            if not self.rx_enabled:
                self.counters["rx_dropped"] += 1
                continue
            with self.lock:
                peers = len(getattr(link.conn, "clients", ()))
                if peers > link.peers:  # a new peer: greet it now, not at the next 1 Hz beat
                    link.peers = peers
                    self._send_message(link, mavlink.MAVLINK_MSG_ID_HEARTBEAT)
                if len(self.links) > 1 and not self._only_for_me(msg):
                    self._forward(link, msg)
                self._handle(link, msg)

    def _only_for_me(self, msg) -> bool:
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        return ts == self.system_id and tc in (0, self.component_id) and ts != 0

    def _forward(self, source: _Link, msg) -> None:
        """PX4's MAVLink forwarding: what one link hears and is not for us alone, the others
        hear unchanged (signature included)."""
        buf = bytes(msg.get_msgbuf())
        for link in self.links:
            if link is not source and self.tx_enabled:
                try:
                    link.conn.write(buf)
                    self.counters["forwarded"] += 1
                except OSError:
                    pass

    def _reject_unsigned(self, _mav, _msg_id: int) -> bool:
        self.counters["unsigned_rejected"] += 1
        return False

    # --- message handling -------------------------------------------------------------
    def _for_me(self, msg) -> bool:
        return msg.target_system in (0, self.system_id) and msg.target_component in (0, self.component_id)

    def _handle(self, link: _Link, msg) -> None:
        mtype = msg.get_type()
        if mtype in ("COMMAND_LONG", "COMMAND_INT"):
            if self._for_me(msg):
                self._command(link, msg)
        elif mtype in ("SET_POSITION_TARGET_LOCAL_NED", "SET_POSITION_TARGET_GLOBAL_INT"):
            if self._for_me(msg):
                self._setpoint(msg, mtype)
        elif mtype == "PARAM_REQUEST_READ":
            if self._for_me(msg):
                name = msg.param_id if msg.param_index < 0 else list(self.params)[msg.param_index] if msg.param_index < len(self.params) else ""
                if name in self.params:
                    self._send_param(link, name)
        elif mtype == "PARAM_REQUEST_LIST":
            if self._for_me(msg):
                for name in self.params:
                    self._send_param(link, name)
        elif mtype == "PARAM_SET":
            if self._for_me(msg) and msg.param_id in self.params:
                value = msg.param_value
                if msg.param_id in INT_PARAMS:
                    value = px4_int_from_wire(value)
                self.set_param(msg.param_id, value)
                self._send_param(link, msg.param_id)
        elif mtype == "TIMESYNC":
            if msg.tc1 == 0:  # a request: answer with our boot time [ns], as PX4 does
                self.counters["timesync_answered"] += 1
                now_ns = int(self.now() * 1e9)
                self._send(link, lambda mav: mav.timesync_send(now_ns, msg.ts1))
        elif mtype.startswith("MISSION_"):
            if getattr(msg, "target_system", 0) in (0, self.system_id):
                self._mission(link, msg, mtype)

    # --- mission protocol: the geofence -----------------------------------------------
    def _mission(self, link: _Link, msg, mtype: str) -> None:
        mission_type = getattr(msg, "mission_type", 0)
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if mission_type != fence.MISSION_TYPE:
            # no missions or rally points here: an empty list, uploads refused
            if mtype == "MISSION_REQUEST_LIST":
                self._send(link, lambda mav: mav.mission_count_send(*src, 0, mission_type))
            elif mtype == "MISSION_COUNT":
                self._send(link, lambda mav: mav.mission_ack_send(
                    *src, mavlink.MAV_MISSION_UNSUPPORTED, mission_type))
            return
        if mtype == "MISSION_COUNT":
            if msg.count == 0:
                self._set_fence([])
                self._send(link, lambda mav: mav.mission_ack_send(*src, mavlink.MAV_MISSION_ACCEPTED, mission_type))
                return
            self._fence_rx[id(link)] = [None] * int(msg.count)
            self._send(link, lambda mav: mav.mission_request_int_send(*src, 0, mission_type))
        elif mtype == "MISSION_ITEM_INT":
            pending = self._fence_rx.get(id(link))
            if pending is None:
                return
            expected = next((i for i, item in enumerate(pending) if item is None), None)
            if msg.seq != expected:  # a repeat or out of order: ask for the one we need
                self._send(link, lambda mav: mav.mission_request_int_send(*src, expected, mission_type))
                return
            pending[expected] = fence.item_from_message(msg)
            if expected + 1 < len(pending):
                self._send(link, lambda mav: mav.mission_request_int_send(*src, expected + 1, mission_type))
                return
            del self._fence_rx[id(link)]
            try:
                fence.validate_items(pending)
                self._set_fence(pending)
                result = mavlink.MAV_MISSION_ACCEPTED
            except ValueError as exc:
                self._status(f"Fence rejected: {exc}"[:50], mavlink.MAV_SEVERITY_WARNING)
                result = mavlink.MAV_MISSION_INVALID
            self._send(link, lambda mav: mav.mission_ack_send(*src, result, mission_type))
        elif mtype == "MISSION_REQUEST_LIST":
            n = len(self.fence_items)
            self._send(link, lambda mav: mav.mission_count_send(*src, n, mission_type))
        elif mtype in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            if not 0 <= msg.seq < len(self.fence_items):
                self._send(link, lambda mav: mav.mission_ack_send(*src, mavlink.MAV_MISSION_INVALID_SEQUENCE, mission_type))
                return
            item = self.fence_items[msg.seq]
            self._send(link, lambda mav: mav.mission_item_int_send(
                *src, msg.seq, fence.FRAME, item.command, 0, 1, float(item.vertex_count), float(item.group),
                0.0, 0.0, item.lat_e7, item.lon_e7, 0.0, mission_type))

    def _set_fence(self, items: list) -> None:
        self.fence_items = list(items)
        self.fence_inclusions, self.fence_exclusions = [], []
        i = 0
        while i < len(items):
            n = items[i].vertex_count
            polygon = [tuple(self.geo.global_int_to_enu(it.lat_e7, it.lon_e7, 0)[:2]) for it in items[i:i + n]]
            (self.fence_inclusions if items[i].command == fence.INCLUSION else self.fence_exclusions).append(polygon)
            i += n
        self.fence_breached = False

    def fence_violation(self) -> str:
        """Why the current position breaks the fence ('' if it does not)."""
        s = self.state
        ceiling = float(self.params["GF_MAX_VER_DIST"])
        if ceiling > 0 and s.z > ceiling:
            return f"above the ceiling {ceiling:g} m"
        if self.fence_inclusions and not any(_inside(s.x, s.y, p) for p in self.fence_inclusions):
            return "outside the fence"
        if any(_inside(s.x, s.y, p) for p in self.fence_exclusions):
            return "inside an exclusion zone"
        return ""

    def _check_fence(self) -> None:
        if not self.in_air:
            return
        why = self.fence_violation()
        if not why:
            self.fence_breached = False
            return
        if self.fence_breached:
            return
        self.fence_breached = True
        self.counters["fence_breaches"] += 1
        action = int(self.params["GF_ACTION"])
        if action == 2:
            self._set_mode(PX4_MAIN_AUTO, SUB_LOITER)
        elif action == 3:
            self._set_mode(PX4_MAIN_AUTO, SUB_RTL)
        elif action in (4, 5):
            self._set_mode(PX4_MAIN_AUTO, SUB_LAND)
        if action:
            self._status(f"Geofence violated: {why}, {self.mode_name}"[:50], mavlink.MAV_SEVERITY_WARNING)

    def _send_param(self, link: _Link, name: str) -> None:
        value = self.params[name]
        if name in INT_PARAMS:
            encoded = px4_int_to_wire(int(value))
            ptype = mavlink.MAV_PARAM_TYPE_INT32
        else:
            encoded, ptype = float(value), mavlink.MAV_PARAM_TYPE_REAL32
        index = list(self.params).index(name)
        self._send(link, lambda mav: mav.param_value_send(name.encode(), encoded, ptype, len(self.params), index))

    def _ack(self, link: _Link, msg, result: int) -> None:
        self._send(
            link,
            lambda mav: mav.command_ack_send(
                msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
            ),
        )

    def _status(self, text: str, severity: int = mavlink.MAV_SEVERITY_INFO) -> None:
        for link in self.links:
            self._send(link, lambda mav: mav.statustext_send(severity, text.encode()[:50]))

    def _offboard_available(self, now: float) -> bool:
        """PX4: OFFBOARD can be entered (or armed in) once a setpoint arrived within
        COM_OF_LOSS_T; the failsafe then watches the stream."""
        return self.sp_last is not None and now - self.sp_last <= float(self.params["COM_OF_LOSS_T"])

    def _set_mode(self, main: int, sub: int = 0) -> None:
        p = self.state
        if (main, sub) != (self.main_mode, self.sub_mode):
            self.hold_point = (p.x, p.y, p.z)
        self.main_mode, self.sub_mode = main, sub

    def _command(self, link: _Link, msg) -> None:
        self.counters["commands"] += 1
        now = self._clock()
        cmd = msg.command
        if msg.get_type() == "COMMAND_INT":
            p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z)
        else:
            p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        ok, denied = mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_DENIED
        if cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] >= 0.5:
                if not self.armed and self.main_mode == PX4_MAIN_OFFBOARD and not self._offboard_available(now):
                    result = denied
                else:
                    if not self.armed:
                        self.armed, self.armed_at = True, now
                        self._status("Armed")
                    result = ok
            else:
                if not self.in_air or int(p[1]) == 21196:
                    self._disarm("Disarmed by command")
                    result = ok
                else:
                    result = denied
        elif cmd == mavlink.MAV_CMD_NAV_TAKEOFF:
            if not self.armed:
                result = denied
            else:
                alt = p[6]
                height = alt - self.home.altitude if math.isfinite(alt) else float(self.params["MIS_TAKEOFF_ALT"])
                self.takeoff_z = max(height, 0.5)
                self._set_mode(PX4_MAIN_AUTO, SUB_TAKEOFF)
                result = ok
        elif cmd == mavlink.MAV_CMD_NAV_LAND:
            self._set_mode(PX4_MAIN_AUTO, SUB_LAND)
            result = ok
        elif cmd == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            self._set_mode(PX4_MAIN_AUTO, SUB_RTL)
            result = ok
        elif cmd == mavlink.MAV_CMD_DO_SET_MODE:
            result = self._do_set_mode(p, now)
        elif cmd == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            stream = self.streams.get(int(p[0]))
            if stream is None:
                result = mavlink.MAV_RESULT_UNSUPPORTED
            else:
                interval = p[1]
                if interval < 0:
                    stream.period = 0.0
                elif interval > 0:
                    stream.period = max(interval * 1e-6, 1.0 / self._max_rate)
                # in phase with every stream of the same period (boot time k * period), so
                # LOCAL_POSITION_NED and GLOBAL_POSITION_INT leave in the same loop
                period = stream.period if stream.period > 0 else 1.0
                stream.next_time = self._t0 + math.ceil((now - self._t0) / period) * period
                result = ok
        elif cmd == mavlink.MAV_CMD_REQUEST_MESSAGE:
            result = ok if self._send_message(link, int(p[0])) else mavlink.MAV_RESULT_UNSUPPORTED
        elif cmd == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._send_message(link, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
            result = ok
        elif cmd == mavlink.MAV_CMD_GET_HOME_POSITION:
            self._send_message(link, mavlink.MAVLINK_MSG_ID_HOME_POSITION)
            result = ok
        else:
            result = mavlink.MAV_RESULT_UNSUPPORTED
        self._ack(link, msg, result)

    def _do_set_mode(self, p, now: float) -> int:
        if not int(p[0]) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return mavlink.MAV_RESULT_UNSUPPORTED
        main, sub = int(p[1]), int(p[2])
        if main == PX4_MAIN_OFFBOARD:
            if not self._offboard_available(now):
                self.counters["offboard_rejected"] += 1
                return mavlink.MAV_RESULT_TEMPORARILY_REJECTED
            self._set_mode(main, 0)
            return mavlink.MAV_RESULT_ACCEPTED
        if main in (MAIN_MANUAL, MAIN_ALTCTL, MAIN_POSCTL):
            self._set_mode(main, 0)
            return mavlink.MAV_RESULT_ACCEPTED
        if main == PX4_MAIN_AUTO and sub in (SUB_LOITER, SUB_RTL, SUB_LAND):
            self._set_mode(main, sub)
            return mavlink.MAV_RESULT_ACCEPTED
        if main == PX4_MAIN_AUTO and sub == SUB_TAKEOFF and self.armed:
            self.takeoff_z = float(self.params["MIS_TAKEOFF_ALT"])
            self._set_mode(main, sub)
            return mavlink.MAV_RESULT_ACCEPTED
        return mavlink.MAV_RESULT_DENIED  # no mission, unknown mode, take-off disarmed

    def _setpoint(self, msg, mtype: str) -> None:
        use = frames.fields_in_use(msg.type_mask)
        if mtype == "SET_POSITION_TARGET_LOCAL_NED":
            if msg.coordinate_frame not in (mavlink.MAV_FRAME_LOCAL_NED,):
                self.counters["setpoints_invalid"] += 1
                return
            pos = tuple(frames.ned_to_enu((msg.x, msg.y, msg.z)))
        else:
            if msg.coordinate_frame not in (mavlink.MAV_FRAME_GLOBAL_INT, mavlink.MAV_FRAME_GLOBAL):
                self.counters["setpoints_invalid"] += 1
                return
            pos = tuple(self.geo.global_int_to_enu(msg.lat_int, msg.lon_int, int(round(msg.alt * 1000))))
        vel = tuple(frames.ned_to_enu((msg.vx, msg.vy, msg.vz)))
        values = (pos if use.position else ()) + (vel if use.velocity else ())
        values += (msg.yaw,) if use.yaw else ()
        values += (msg.yaw_rate,) if use.yaw_rate else ()
        if not (use.position or use.velocity) or not all(math.isfinite(v) for v in values):
            self.counters["setpoints_invalid"] += 1
            return
        self.sp_kind = "position_velocity" if use.position and use.velocity else "position" if use.position else "velocity"
        self.sp_pos_enu = pos
        self.sp_vel_enu = vel if use.velocity else (0.0, 0.0, 0.0)
        self.sp_yaw_enu = frames.yaw_ned_to_enu(msg.yaw) if use.yaw else None
        self.sp_yaw_rate_enu = frames.yaw_rate_ned_to_enu(msg.yaw_rate) if use.yaw_rate else 0.0
        now = self._clock()
        if self.sp_last is None or now - self.sp_last > 1.0 / PX4_MIN_STREAM_RATE:
            self.sp_stream_start = now  # a gap (below PX4's 2 Hz): a new stream starts
        self.sp_last = now
        self.counters["setpoints"] += 1

    # --- physics --------------------------------------------------------------------
    def _disarm(self, text: str) -> None:
        if self.armed:
            self._status(text)
        self.armed = False
        if self.main_mode == PX4_MAIN_AUTO and self.sub_mode in (SUB_TAKEOFF, SUB_LAND, SUB_RTL):
            self._set_mode(PX4_MAIN_AUTO, SUB_LOITER)
        self.state = VehicleState(x=self.state.x, y=self.state.y, z=self.state.z, yaw=self.state.yaw, t=self.state.t)

    def _goto(self, target, speed_h: float, speed_up: float, speed_down: float, kp: float = 1.0):
        s = self.state
        vx, vy = kp * (target[0] - s.x), kp * (target[1] - s.y)
        h = math.hypot(vx, vy)
        if h > speed_h:
            vx, vy = vx * speed_h / h, vy * speed_h / h
        vz = max(-speed_down, min(speed_up, kp * (target[2] - s.z)))
        return vx, vy, vz

    def _offboard_failsafe(self, now: float) -> None:
        action = int(self.params["COM_OBL_RC_ACT"])
        self.counters["offboard_failsafes"] += 1
        if action == 3:
            self._set_mode(PX4_MAIN_AUTO, SUB_RTL)
        elif action == 4:
            self._set_mode(PX4_MAIN_AUTO, SUB_LAND)
        else:
            self._set_mode(PX4_MAIN_AUTO, SUB_LOITER)
        text = f"Failsafe: offboard lost, {self.mode_name}"
        self.failsafe_log.append(text)
        self._status(text, mavlink.MAV_SEVERITY_WARNING)

    def _physics(self, t: float) -> None:
        s = self.state
        dt = self.dt
        self.state_time = t + dt  # the state below describes the end of this step
        if not self.armed:
            self.accel = (0.0, 0.0, 0.0)
            return
        if self.main_mode == PX4_MAIN_OFFBOARD and (
            self.sp_last is None or t - self.sp_last > float(self.params["COM_OF_LOSS_T"])
        ):
            self._offboard_failsafe(t)
        lim = self.limits
        vmax_h, vup, vdown = lim.horizontal_speed_max, lim.vertical_speed_max, -lim.vertical_speed_min
        yaw_rate = 0.0
        if self.main_mode == PX4_MAIN_OFFBOARD:
            if self.sp_kind == "velocity":
                vx, vy, vz = self.sp_vel_enu
            else:
                px, py, pz = self._goto(self.sp_pos_enu, vmax_h, vup, vdown)
                fx, fy, fz = self.sp_vel_enu
                vx, vy, vz = px + fx, py + fy, pz + fz
            if self.sp_yaw_enu is not None:
                yaw_rate = 2.0 * wrap_angle(self.sp_yaw_enu - s.yaw)
            else:
                yaw_rate = self.sp_yaw_rate_enu
        elif self.main_mode == PX4_MAIN_AUTO and self.sub_mode == SUB_TAKEOFF:
            target = (self.hold_point[0], self.hold_point[1], self.takeoff_z)
            vx, vy, vz = self._goto(target, 2.0, float(self.params["MPC_TKO_SPEED"]), vdown)
            if abs(s.z - self.takeoff_z) < 0.1:
                self._set_mode(PX4_MAIN_AUTO, SUB_LOITER)
        elif self.main_mode == PX4_MAIN_AUTO and self.sub_mode == SUB_LAND:
            vx, vy, _ = self._goto(self.hold_point, 2.0, vup, vdown)
            vz = -float(self.params["MPC_LAND_SPEED"])
        elif self.main_mode == PX4_MAIN_AUTO and self.sub_mode == SUB_RTL:
            rtl_z = max(float(self.params["RTL_RETURN_ALT"]), 0.0)
            far = math.hypot(s.x, s.y) > 1.0
            if far and s.z < rtl_z - 0.5:
                vx, vy, vz = self._goto((s.x, s.y, rtl_z), 0.5, vup, vdown)
            elif far:
                vx, vy, vz = self._goto((0.0, 0.0, max(s.z, rtl_z)), float(self.params["MPC_XY_CRUISE"]), vup, vdown)
            else:
                vx, vy, _ = self._goto((0.0, 0.0, 0.0), 1.0, vup, vdown)
                vz = -float(self.params["MPC_LAND_SPEED"])
        else:  # AUTO.LOITER, AUTO.READY, POSCTL, ALTCTL, MANUAL: hold the point (no RC here)
            vx, vy, vz = self._goto(self.hold_point, vmax_h, vup, vdown)
        old = s
        self.state = step(s, Setpoint(vx, vy, vz, yaw_rate), lim, dt, self.tau, ground_z=self.ground_z(s.x, s.y))
        n = self.state
        self.accel = ((n.vx - old.vx) / dt, (n.vy - old.vy) / dt, (n.vz - old.vz) / dt)
        self.flight_time += dt
        self._check_fence()
        self._camera(t)
        on_ground = n.z - self.ground_z(n.x, n.y) <= ON_GROUND_Z and n.vz <= 0.05
        if not on_ground:
            self.in_air, self.landed_since = True, None
        elif self.landed_since is None:
            self.landed_since = t
            self.in_air = False
        if on_ground and self.landed_since is not None:
            was_flying = self.main_mode == PX4_MAIN_AUTO and self.sub_mode in (SUB_LAND, SUB_RTL)
            if was_flying and t - self.landed_since >= float(self.params["COM_DISARM_LAND"]):
                self._disarm("Landing detected: disarmed")
            prflt = float(self.params["COM_DISARM_PRFLT"])
            if prflt > 0 and not was_flying and t - max(self.landed_since, self.armed_at) >= prflt and vz <= 0.1:
                self._disarm("Disarmed: no take-off")

    def ground_z(self, x: float, y: float) -> float:
        """Ground height [m] under ENU (x, y) of home."""
        return 0.0 if self._ground is None else self._ground(x, y)

    def _camera(self, t: float) -> None:
        """Time-based trigger (TRIG_MODE 2): one image every TRIG_INTERVAL while armed."""
        if int(self.params["TRIG_MODE"]) != 2:
            self._next_trigger = None
            return
        interval = float(self.params["TRIG_INTERVAL"]) * 1e-3
        if not interval > 0:
            return
        boot_t = t - self._t0
        if self._next_trigger is None:
            self._next_trigger = boot_t
        if boot_t + 1e-9 < self._next_trigger:
            return
        self._next_trigger += interval * max(1, math.floor((boot_t - self._next_trigger) / interval) + 1)
        index = self.images_taken
        self.images_taken += 1
        s = self.state
        lat, lon, alt = self.geo.enu_to_geodetic((s.x, s.y, s.z))
        roll, pitch, yaw = self._attitude()
        q_ned = _ned_frd_quaternion(roll, pitch, yaw)  # (w, x, y, z), as MAVLink wants it
        boot_ms = int(boot_t * 1000.0) & 0xFFFFFFFF
        utc_us = int((time.time() - (self._clock() - t)) * 1e6)
        for link in self.links:
            self._send(link, lambda mav: mav.camera_trigger_send(utc_us, index))
            self._send(link, lambda mav: mav.camera_image_captured_send(
                boot_ms, utc_us, 0, int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000)),
                int(round(s.z * 1000)), q_ned, index, 1, b""))

    # --- telemetry --------------------------------------------------------------------
    def _send(self, link: _Link, fn) -> None:
        if not self.tx_enabled:
            return
        try:
            fn(link.conn.mav)
        except OSError:
            pass

    def _boot_ms(self) -> int:
        return int(self.now() * 1000.0) & 0xFFFFFFFF

    def _send_streams(self, now: float) -> None:
        due = []
        for msg_id, stream in self.streams.items():
            if stream.period > 0 and now >= stream.next_time:
                due.append(msg_id)
                stream.next_time = max(stream.next_time + stream.period, now - stream.period)
        if not due:
            return
        with self.lock:
            for link in self.links:
                for msg_id in due:
                    self._send_message(link, msg_id)

    def _attitude(self) -> tuple[float, float, float]:
        """(roll, pitch, yaw) FRD/NED from the acceleration the vehicle is flying."""
        s = self.state
        ax, ay, az = self.accel
        c, si = math.cos(s.yaw), math.sin(s.yaw)
        a_fwd, a_left = ax * c + ay * si, -ax * si + ay * c
        thrust_up = max(GRAVITY + az, 0.1)
        pitch_flu = math.atan2(a_fwd, thrust_up)      # nose down to accelerate forward
        roll_flu = -math.atan2(a_left, thrust_up)     # left side down to accelerate left
        cr, sr = math.cos(roll_flu / 2), math.sin(roll_flu / 2)
        cp, sp = math.cos(pitch_flu / 2), math.sin(pitch_flu / 2)
        cy, sy = math.cos(s.yaw / 2), math.sin(s.yaw / 2)
        q = (sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy, cr * cp * cy + sr * sp * sy)
        return frames.enu_quaternion_to_attitude_ned(q)

    def _custom_mode(self) -> int:
        return px4_custom_mode(self.main_mode, self.sub_mode if self.main_mode == PX4_MAIN_AUTO else 0)

    def _landed_state(self) -> int:
        if not self.in_air:
            return mavlink.MAV_LANDED_STATE_ON_GROUND
        if self.main_mode == PX4_MAIN_AUTO and self.sub_mode == SUB_TAKEOFF:
            return mavlink.MAV_LANDED_STATE_TAKEOFF
        if self.main_mode == PX4_MAIN_AUTO and self.sub_mode == SUB_LAND:
            return mavlink.MAV_LANDED_STATE_LANDING
        return mavlink.MAV_LANDED_STATE_IN_AIR

    def _send_message(self, link: _Link, msg_id: int) -> bool:
        s = self.state
        m = mavlink
        # positions and attitude carry the time of the physics step they come from
        boot = int(round((self.state_time - self._t0) * 1000.0)) & 0xFFFFFFFF
        if msg_id == m.MAVLINK_MSG_ID_HEARTBEAT:
            base = m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | m.MAV_MODE_FLAG_STABILIZE_ENABLED
            if self.main_mode in (PX4_MAIN_AUTO, PX4_MAIN_OFFBOARD):
                base |= m.MAV_MODE_FLAG_GUIDED_ENABLED | m.MAV_MODE_FLAG_AUTO_ENABLED
            if self.armed:
                base |= m.MAV_MODE_FLAG_SAFETY_ARMED
            status = m.MAV_STATE_ACTIVE if self.armed else m.MAV_STATE_STANDBY
            custom = self._custom_mode()
            self._send(link, lambda mav: mav.heartbeat_send(m.MAV_TYPE_QUADROTOR, m.MAV_AUTOPILOT_PX4, base, custom, status))
        elif msg_id == m.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            lat, lon, alt = self.geo.enu_to_geodetic((s.x, s.y, s.z))
            vn, ve, vd = frames.enu_to_ned((s.vx, s.vy, s.vz))
            hdg = frames.heading_cdeg(frames.yaw_enu_to_ned(s.yaw))
            self._send(link, lambda mav: mav.global_position_int_send(
                boot, int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000)),
                int(round(s.z * 1000)), int(round(vn * 100)), int(round(ve * 100)), int(round(vd * 100)), hdg))
        elif msg_id == m.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            x, y, z = frames.enu_to_ned((s.x, s.y, s.z))
            vx, vy, vz = frames.enu_to_ned((s.vx, s.vy, s.vz))
            self._send(link, lambda mav: mav.local_position_ned_send(boot, x, y, z, vx, vy, vz))
        elif msg_id == m.MAVLINK_MSG_ID_ATTITUDE:
            roll, pitch, yaw = self._attitude()
            rates = frames.flu_to_frd((0.0, 0.0, s.yaw_rate))
            self._send(link, lambda mav: mav.attitude_send(boot, roll, pitch, yaw, *rates))
        elif msg_id == m.MAVLINK_MSG_ID_HOME_POSITION:
            h = self.home
            self._send(link, lambda mav: mav.home_position_send(
                int(round(h.latitude * 1e7)), int(round(h.longitude * 1e7)), int(round(h.altitude * 1000)),
                0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, int(self.now() * 1e6)))
        elif msg_id == m.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
            landed = self._landed_state()
            self._send(link, lambda mav: mav.extended_sys_state_send(m.MAV_VTOL_STATE_UNDEFINED, landed))
        elif msg_id == m.MAVLINK_MSG_ID_SYS_STATUS:
            # PREARM_CHECK set in all three: "pre-arm checks pass" (MAVSDK's is_armable)
            sensors = (m.MAV_SYS_STATUS_SENSOR_3D_GYRO | m.MAV_SYS_STATUS_SENSOR_3D_ACCEL | m.MAV_SYS_STATUS_SENSOR_3D_MAG
                       | m.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | m.MAV_SYS_STATUS_SENSOR_GPS
                       | m.MAV_SYS_STATUS_PREARM_CHECK)
            volts, amps, remaining = self._battery()
            self._send(link, lambda mav: mav.sys_status_send(
                sensors, sensors, sensors, 200, int(volts * 1000), int(amps * 100), int(remaining * 100), 0, 0, 0, 0, 0, 0))
        elif msg_id == m.MAVLINK_MSG_ID_BATTERY_STATUS:
            volts, amps, remaining = self._battery()
            cell = int(volts / 4 * 1000)
            cells = [cell] * 4 + [65535] * 6
            self._send(link, lambda mav: mav.battery_status_send(
                0, m.MAV_BATTERY_FUNCTION_ALL, m.MAV_BATTERY_TYPE_LIPO, 2500, cells, int(amps * 100), -1, -1,
                int(remaining * 100)))
        elif msg_id == m.MAVLINK_MSG_ID_GPS_RAW_INT:
            lat, lon, alt = self.geo.enu_to_geodetic((s.x, s.y, s.z))
            speed = int(round(math.hypot(s.vx, s.vy) * 100))
            self._send(link, lambda mav: mav.gps_raw_int_send(
                int(self.now() * 1e6), m.GPS_FIX_TYPE_3D_FIX, int(round(lat * 1e7)), int(round(lon * 1e7)),
                int(round(alt * 1000)), 80, 120, speed, 65535, 14))
        elif msg_id == m.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            caps = (m.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | m.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                    | m.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
                    | m.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                    | m.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT)
            version = (1 << 24) | (15 << 16) | (0 << 8) | 255  # "1.15.0 release"
            self._send(link, lambda mav: mav.autopilot_version_send(
                caps, version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0x5AE0000 + self.system_id))
        else:
            return False
        return True

    def _battery(self) -> tuple[float, float, float]:
        remaining = max(0.0, 1.0 - self.flight_time / max(self.limits.endurance, 1.0))
        volts = 4 * (3.5 + 0.7 * remaining)
        amps = 15.0 if self.armed else 0.5
        return volts, amps, remaining


def _inside(x: float, y: float, polygon: list[tuple[float, float]]) -> bool:
    """Point in polygon (even-odd rule)."""
    inside = False
    n = len(polygon)
    for i in range(n):
        x1, y1 = polygon[i]
        x2, y2 = polygon[(i + 1) % n]
        if (y1 > y) != (y2 > y) and x < x1 + (y - y1) * (x2 - x1) / (y2 - y1):
            inside = not inside
    return inside


def _ned_frd_quaternion(roll: float, pitch: float, yaw: float) -> list[float]:
    """Quaternion (w, x, y, z) of the FRD body in NED from ZYX Euler angles."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return [cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy]


def _parse_params(items: list[str]) -> dict[str, float]:
    out = {}
    for item in items:
        if "=" not in item:
            raise ValueError(f"--param {item!r}: use NAME=VALUE")
        name, value = item.split("=", 1)
        out[name.strip()] = float(value)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="mavlink_vehicle_sim", description=__doc__.split("\n\n")[0])
    parser.add_argument("--listen", action="append", default=[], metavar="URL",
                        help="pymavlink endpoint, e.g. udpin:127.0.0.1:14600 (repeatable)")
    parser.add_argument("--home", nargs=3, type=float, metavar=("LAT", "LON", "ALT"),
                        default=(PAPER_HOME.latitude, PAPER_HOME.longitude, PAPER_HOME.altitude))
    parser.add_argument("--uav", default="matrice_210_v2", help="UAV preset (Table 2)")
    parser.add_argument("--system-id", type=int, default=1)
    parser.add_argument("--rate", type=float, default=50.0, help="physics rate [Hz]")
    parser.add_argument("--telemetry-rate", type=float, default=50.0, help="position/attitude rate [Hz]")
    parser.add_argument("--tau", type=float, default=0.4, help="velocity time constant [s]")
    parser.add_argument("--start-height", type=float, default=0.0,
                        help="start airborne, armed, in AUTO.LOITER at this height [m]")
    parser.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                        help=f"PX4-style parameter ({', '.join(DEFAULT_PARAMS)})")
    parser.add_argument("--camera", default=None,
                        help="camera preset (Table 3): time-based trigger at its capture interval (TRIG_MODE 2)")
    parser.add_argument("--signing-key", help="MAVLink 2 signing key file (32 bytes or 64 hex digits)")
    parser.add_argument("--terrain", default=None, metavar="FILE",
                        help="terrain .npz (mavlink_bridge.ground.save_terrain): the ground (default: flat at home)")
    parser.add_argument("--duration", type=float, default=0.0, help="exit after this many seconds (0: run)")
    args = parser.parse_args(argv)
    try:
        key = load_signing_key(args.signing_key) if args.signing_key else None
        params: dict[str, float] = {}
        if args.camera:
            interval = camera_spec(args.camera).capture_interval
            params.update({"TRIG_MODE": 2, "TRIG_INTERVAL": interval * 1000.0})
        params.update(_parse_params(args.param))
        home = GeoAnchor(*args.home)
        ground = load_terrain(args.terrain, home).height if args.terrain else None
        sim = VehicleSim(
            args.listen or ["udpin:127.0.0.1:14600"], home, args.uav, args.system_id, 1,
            args.rate, args.telemetry_rate, args.tau, args.start_height, params, key, ground=ground,
        )
    except (ValueError, KeyError, OSError) as exc:
        print(f"mavlink_vehicle_sim: {exc}", file=sys.stderr)
        return 2
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    sim.start()
    print(f"mavlink_vehicle_sim ready: {', '.join(link.url for link in sim.links)}", flush=True)
    stop.wait(args.duration if args.duration > 0 else None)
    sim.stop()
    print(f"mavlink_vehicle_sim done: mode {sim.mode_name}, armed {sim.armed}, {sim.counters}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
