"""A small PX4-like autopilot written with pymavlink, independent of the project's
simulator, whose failures the tests switch on: HOME_POSITION only once released (and
REQUEST_MESSAGE for it FAILED until then), OFFBOARD denied, the position stream stopped
while heartbeats go on, heartbeats stopped, packets signed with a wrong key.

It stands still at home (take-off jumps to the commanded altitude) and records every
command it receives with its time, so a test can check what the bridge asked and when.
"""
from __future__ import annotations

import struct
import threading
import time

from pymavlink import mavutil

from mavlink_bridge.dialect import px4_custom_mode
from mavlink_bridge.link import mavlink

HOST = "127.0.0.1"
LOITER, OFFBOARD = (4, 3), (6, 0)
SENSORS = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
           | mavlink.MAV_SYS_STATUS_SENSOR_GPS | mavlink.MAV_SYS_STATUS_PREARM_CHECK)


class ScriptedPX4:
    def __init__(self, port: int, home=(45.2368, 14.2031, 250.0), *, release_home: bool = True,
                 deny_offboard: bool = False, armed_in_air: float = 0.0, signing_key: bytes | None = None,
                 params: dict[str, float] | None = None):
        self.conn = mavutil.mavlink_connection(f"udpin:{HOST}:{port}", source_system=1, source_component=1)
        if signing_key is not None:
            self.conn.setup_signing(signing_key, sign_outgoing=True, allow_unsigned_callback=lambda *_: False)
        self.home = home
        self.home_released_at = time.monotonic() if release_home else None
        self.deny_offboard = deny_offboard
        self.armed = armed_in_air > 0
        self.rel_alt = float(armed_in_air)
        self.mode = LOITER
        self.params = {"COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 5, "GF_ACTION": 2, **(params or {})}
        self.position_on = True
        self.heartbeat_on = True
        # (time, command, params, result) of each command's first send; a resend after a
        # late ack (confirmation > 0) is the same request and goes to `retransmissions`
        self.commands: list[tuple[float, int, tuple, int]] = []
        self.retransmissions: list[tuple[float, int, tuple, int]] = []
        self.setpoints = 0
        self.last_setpoint = -1.0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    # --- the test's switches ----------------------------------------------------------
    def release_home(self) -> None:
        self.home_released_at = time.monotonic()

    def disarm(self) -> None:
        """As if it had landed and disarmed by itself."""
        self.armed, self.rel_alt, self.mode = False, 0.0, LOITER

    def send_wrong_key(self, n: int) -> None:
        """n heartbeats signed with a key the bridge does not have."""
        forger = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        forger.signing.secret_key = bytes(range(32))
        forger.signing.sign_outgoing = True
        forger.signing.link_id = 7
        forger.signing.timestamp = int(time.time() * 1e5)
        for _ in range(n):
            msg = forger.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0, 0)
            self.conn.write(msg.pack(forger))

    def requests(self, command: int, main_mode: int | None = None) -> list[tuple[float, int]]:
        with self._lock:
            return [(t, r) for t, c, p, r in self.commands
                    if c == command and (main_mode is None or int(p[1]) == main_mode)]

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.conn.close()

    # --- the autopilot ------------------------------------------------------------------
    @property
    def home_known(self) -> bool:
        return self.home_released_at is not None

    def _run(self) -> None:
        due = {"hb": 0.0, "pos": 0.0, "slow": 0.0}
        while not self._stop.is_set():
            now = time.monotonic()
            if self.conn.clients:
                if now >= due["hb"] and self.heartbeat_on:
                    self._heartbeat()
                    due["hb"] = now + 0.2
                if now >= due["pos"] and self.heartbeat_on and self.position_on:
                    self._position(now)
                    due["pos"] = now + 0.05
                if now >= due["slow"] and self.heartbeat_on:
                    self._slow(now)
                    due["slow"] = now + 1.0
            msg = self.conn.recv_match(blocking=True, timeout=0.01)
            if msg is not None:
                self._handle(msg)

    def _heartbeat(self) -> None:
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
        self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, base,
                                     px4_custom_mode(*self.mode), mavlink.MAV_STATE_ACTIVE)

    def _position(self, now: float) -> None:
        lat, lon, alt = self.home
        boot = int(now * 1000) & 0xFFFFFFFF
        self.conn.mav.global_position_int_send(boot, int(lat * 1e7), int(lon * 1e7), int((alt + self.rel_alt) * 1000),
                                               int(self.rel_alt * 1000), 0, 0, 0, 0)
        self.conn.mav.attitude_send(boot, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

    def _slow(self, now: float) -> None:
        lat, lon, alt = self.home
        self.conn.mav.sys_status_send(SENSORS, SENSORS, SENSORS, 200, 15000, 100, 80, 0, 0, 0, 0, 0, 0)
        self.conn.mav.gps_raw_int_send(int(now * 1e6), 3, int(lat * 1e7), int(lon * 1e7), int(alt * 1000),
                                       80, 120, 0, 65535, 14)
        landed = mavlink.MAV_LANDED_STATE_IN_AIR if self.rel_alt > 0.5 else mavlink.MAV_LANDED_STATE_ON_GROUND
        self.conn.mav.extended_sys_state_send(0, landed)
        if self.home_known:
            self._send_home()

    def _send_home(self) -> None:
        lat, lon, alt = self.home
        self.conn.mav.home_position_send(int(lat * 1e7), int(lon * 1e7), int(alt * 1000), 0, 0, 0,
                                         [1, 0, 0, 0], 0, 0, 0, 0)

    def _handle(self, msg) -> None:
        mtype = msg.get_type()
        if mtype == "COMMAND_LONG" and msg.target_system in (0, 1):
            self._command(msg)
        elif mtype == "SET_POSITION_TARGET_LOCAL_NED":
            self.setpoints += 1
            self.last_setpoint = time.monotonic()
        elif mtype == "PARAM_REQUEST_READ":
            name = msg.param_id
            if name in self.params:
                value = self.params[name]
                if isinstance(value, int):  # PX4 sends integers bytewise
                    wire, ptype = struct.unpack("<f", struct.pack("<i", value))[0], mavlink.MAV_PARAM_TYPE_INT32
                else:
                    wire, ptype = float(value), mavlink.MAV_PARAM_TYPE_REAL32
                self.conn.mav.param_value_send(name.encode(), wire, ptype, len(self.params), 65535)

    def _command(self, msg) -> None:
        c = msg.command
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        ok, result = mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_ACCEPTED
        if c == mavlink.MAV_CMD_REQUEST_MESSAGE and int(p[0]) == mavlink.MAVLINK_MSG_ID_HOME_POSITION:
            if self.home_known:
                self._send_home()
            else:
                result = mavlink.MAV_RESULT_FAILED  # PX4 answers so while it has no home
        elif c == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            self.armed = p[0] > 0.5
        elif c == mavlink.MAV_CMD_NAV_TAKEOFF:
            if self.armed:
                self.rel_alt = p[6] - self.home[2]
            else:
                result = mavlink.MAV_RESULT_DENIED
        elif c == mavlink.MAV_CMD_DO_SET_MODE:
            main, sub = int(p[1]), int(p[2])
            if main == OFFBOARD[0]:
                fresh = time.monotonic() - self.last_setpoint < float(self.params["COM_OF_LOSS_T"])
                if self.deny_offboard or not fresh:
                    result = mavlink.MAV_RESULT_DENIED
                else:
                    self.mode = OFFBOARD
            else:
                self.mode = (main, sub)
        with self._lock:
            log = self.commands if msg.confirmation == 0 else self.retransmissions
            log.append((time.monotonic(), c, p, result))
        self.conn.mav.command_ack_send(c, result if result is not None else ok, 0, 0,
                                       msg.get_srcSystem(), msg.get_srcComponent())
        if result == mavlink.MAV_RESULT_ACCEPTED:
            self._heartbeat()  # tell the mode / armed change at once, as PX4 does
