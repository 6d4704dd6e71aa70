"""The autopilot's telemetry as typed state: pure decoders from MAVLink messages to
:class:`VehicleTelemetry` fields (no ROS, no I/O, no threads; the session applies them
under its lock).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable

from mavlink_bridge.dialect import Dialect, Mode, mode_from_custom
from mavlink_bridge.link import mavlink

# BATTERY_STATUS younger than this wins over SYS_STATUS's battery fields
BATTERY_STATUS_PRECEDENCE = 5.0  # [s]


@dataclass
class VehicleTelemetry:
    """Latest telemetry of the autopilot; ``*_time`` are receipt times (monotonic s)."""

    system_id: int = 0
    component_id: int = 0
    autopilot: int = 0
    vehicle_type: int = 0
    base_mode: int = 0
    custom_mode: int = 0
    system_status: int = 0
    armed: bool = False
    mode: Mode = Mode.UNKNOWN
    heartbeat_time: float | None = None
    # GLOBAL_POSITION_INT
    latitude: float | None = None          # [deg]
    longitude: float | None = None         # [deg]
    altitude_amsl: float | None = None     # [m]
    relative_altitude: float | None = None # [m] above home
    velocity_ned: tuple[float, float, float] | None = None  # [m/s]
    heading: float | None = None           # NED yaw [rad] (GLOBAL_POSITION_INT.hdg)
    global_time: float | None = None
    time_boot_ms: int = 0
    # LOCAL_POSITION_NED (autopilot's local origin)
    local_position_ned: tuple[float, float, float] | None = None
    local_velocity_ned: tuple[float, float, float] | None = None
    local_time: float | None = None
    local_time_boot_ms: int = -1
    # ATTITUDE (FRD in NED)
    roll: float | None = None
    pitch: float | None = None
    yaw: float | None = None
    body_rates_frd: tuple[float, float, float] | None = None
    attitude_time: float | None = None
    # HOME_POSITION
    home_latitude: float | None = None
    home_longitude: float | None = None
    home_altitude: float | None = None
    home_local_ned: tuple[float, float, float] | None = None  # home in the local frame [m]
    home_time: float | None = None
    # battery (BATTERY_STATUS, else SYS_STATUS)
    battery_voltage: float | None = None   # [V]
    battery_current: float | None = None   # [A]
    battery_remaining: float | None = None # [0, 1]
    battery_time: float | None = None
    # EXTENDED_SYS_STATE, GPS_RAW_INT
    landed_state: int = 0                  # MAV_LANDED_STATE
    gps_fix_type: int | None = None        # None: no GPS_RAW_INT received
    satellites: int = 0
    # SYS_STATUS onboard_control_sensors (present, enabled, health); None: none received
    sensors: tuple[int, int, int] | None = None
    last_status_text: str = ""


Fields = dict[str, Any]
# (message, receipt time, current telemetry) -> the fields it sets
Decoder = Callable[[Any, float, VehicleTelemetry], Fields]


def _current(value: int) -> float | None:
    return None if value < 0 else value * 0.01  # [cA] -> [A]; -1: unknown


def _remaining(value: int) -> float | None:
    return None if value < 0 else value / 100.0  # [%] -> [0, 1]; -1: unknown


def global_position_int(msg, now: float, _t: VehicleTelemetry) -> Fields:
    return {
        "latitude": msg.lat * 1e-7, "longitude": msg.lon * 1e-7,
        "altitude_amsl": msg.alt * 1e-3, "relative_altitude": msg.relative_alt * 1e-3,
        "velocity_ned": (msg.vx * 0.01, msg.vy * 0.01, msg.vz * 0.01),
        "heading": None if msg.hdg == 65535 else math.radians(msg.hdg * 0.01),
        "time_boot_ms": msg.time_boot_ms, "global_time": now,
    }


def local_position_ned(msg, now: float, _t: VehicleTelemetry) -> Fields:
    return {"local_position_ned": (msg.x, msg.y, msg.z), "local_velocity_ned": (msg.vx, msg.vy, msg.vz),
            "local_time": now, "local_time_boot_ms": msg.time_boot_ms}


def attitude(msg, now: float, _t: VehicleTelemetry) -> Fields:
    return {"roll": msg.roll, "pitch": msg.pitch, "yaw": msg.yaw,
            "body_rates_frd": (msg.rollspeed, msg.pitchspeed, msg.yawspeed), "attitude_time": now}


def home_position(msg, now: float, _t: VehicleTelemetry) -> Fields:
    return {"home_latitude": msg.latitude * 1e-7, "home_longitude": msg.longitude * 1e-7,
            "home_altitude": msg.altitude * 1e-3, "home_local_ned": (msg.x, msg.y, msg.z), "home_time": now}


def extended_sys_state(msg, _now: float, _t: VehicleTelemetry) -> Fields:
    return {"landed_state": msg.landed_state}


def battery_status(msg, now: float, _t: VehicleTelemetry) -> Fields:
    cells = [c for c in msg.voltages if c != 65535]
    return {"battery_voltage": sum(cells) * 1e-3 if cells else None,
            "battery_current": _current(msg.current_battery),
            "battery_remaining": _remaining(msg.battery_remaining), "battery_time": now}


def sys_status(msg, now: float, t: VehicleTelemetry) -> Fields:
    """Sensors always; the battery only without a recent BATTERY_STATUS (more exact)."""
    fields: Fields = {"sensors": (msg.onboard_control_sensors_present, msg.onboard_control_sensors_enabled,
                                  msg.onboard_control_sensors_health)}
    if t.battery_time is None or now - t.battery_time > BATTERY_STATUS_PRECEDENCE:
        fields.update(battery_voltage=None if msg.voltage_battery == 65535 else msg.voltage_battery * 1e-3,
                      battery_current=_current(msg.current_battery),
                      battery_remaining=_remaining(msg.battery_remaining))
    return fields


def gps_raw_int(msg, _now: float, _t: VehicleTelemetry) -> Fields:
    return {"gps_fix_type": msg.fix_type, "satellites": msg.satellites_visible}


def statustext(msg, _now: float, _t: VehicleTelemetry) -> Fields:
    return {"last_status_text": msg.text}


DECODERS: dict[str, Decoder] = {
    "GLOBAL_POSITION_INT": global_position_int,
    "LOCAL_POSITION_NED": local_position_ned,
    "ATTITUDE": attitude,
    "HOME_POSITION": home_position,
    "EXTENDED_SYS_STATE": extended_sys_state,
    "BATTERY_STATUS": battery_status,
    "SYS_STATUS": sys_status,
    "GPS_RAW_INT": gps_raw_int,
    "STATUSTEXT": statustext,
}


def decode(msg, now: float, t: VehicleTelemetry) -> Fields:
    """The telemetry fields a message sets ({} for messages that carry none)."""
    decoder = DECODERS.get(msg.get_type())
    return decoder(msg, now, t) if decoder is not None else {}


def heartbeat(msg, source: tuple[int, int], dialect: Dialect, now: float) -> Fields:
    """The fields an autopilot's HEARTBEAT sets (identity, arming, mode)."""
    return {
        "system_id": source[0], "component_id": source[1],
        "autopilot": msg.autopilot, "vehicle_type": msg.type,
        "base_mode": msg.base_mode, "custom_mode": msg.custom_mode, "system_status": msg.system_status,
        "armed": bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED),
        "mode": mode_from_custom(dialect, msg.custom_mode),
        "heartbeat_time": now,
    }


def is_autopilot_heartbeat(msg) -> bool:
    """Ground stations, companions and cameras send heartbeats too: not autopilots."""
    return msg.type != mavlink.MAV_TYPE_GCS and msg.autopilot != mavlink.MAV_AUTOPILOT_INVALID


def apply(t: VehicleTelemetry, fields: Fields) -> None:
    for name, value in fields.items():
        setattr(t, name, value)
