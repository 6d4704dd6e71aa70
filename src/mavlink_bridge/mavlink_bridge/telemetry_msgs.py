"""The autopilot's battery and GNSS telemetry as the bridge's ``battery`` and ``gps/fix``
messages (sensor_msgs types only, no rclpy). ``t`` is the session's telemetry
(:class:`mavlink_bridge.telemetry.VehicleTelemetry`)."""
from __future__ import annotations

from typing import Any

from sensor_msgs.msg import BatteryState, NavSatFix, NavSatStatus

from mavlink_bridge.bridge_state import battery_readings, gps_fix


def battery_state(t: Any, stamp: Any, frame_id: str) -> BatteryState:
    """sensor_msgs/BatteryState of ``t`` (unknown values NaN: MAVLink reports no charge,
    capacity or temperature) stamped ``stamp`` (a builtin_interfaces/Time)."""
    msg = BatteryState()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.voltage, msg.current, msg.percentage, msg.present = battery_readings(t)
    msg.charge = msg.capacity = msg.design_capacity = msg.temperature = float("nan")
    msg.power_supply_status = BatteryState.POWER_SUPPLY_STATUS_DISCHARGING
    msg.power_supply_technology = BatteryState.POWER_SUPPLY_TECHNOLOGY_LIPO
    return msg


def new_fix(frame_id: str) -> NavSatFix:
    """The ``gps/fix`` message before any position: what never changes (GPS, no covariance)."""
    fix = NavSatFix()
    fix.header.frame_id = frame_id
    fix.status.service = NavSatStatus.SERVICE_GPS
    fix.position_covariance_type = NavSatFix.COVARIANCE_TYPE_UNKNOWN
    return fix


def update_fix(fix: NavSatFix, t: Any, stamp: Any) -> NavSatFix:
    """``fix`` (of :func:`new_fix`) at the position of ``t`` (AMSL altitude), stamped ``stamp``."""
    fix.header.stamp = stamp
    fix.latitude, fix.longitude, fix.altitude = t.latitude, t.longitude, t.altitude_amsl
    fix.status.status = NavSatStatus.STATUS_FIX if gps_fix(t) else NavSatStatus.STATUS_NO_FIX
    return fix
