"""The pure telemetry decoders (mavlink_bridge.telemetry) and the dialect tables'
parameter encoding, on MAVLink messages sent through pymavlink's own encoder and parser."""
import math

import pytest

from mavlink_bridge import telemetry
from mavlink_bridge.dialect import (
    Dialect,
    Mode,
    dialect_of,
    param_from_wire,
    param_to_wire,
    px4_custom_mode,
    px4_int_from_wire,
    px4_int_to_wire,
)
from mavlink_bridge.link import mavlink


def wire(msg):
    """``msg`` packed by one MAVLink endpoint and parsed by another (system 1, component 1)."""
    sender = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    data = msg.pack(sender)
    parsed = mavlink.MAVLink(None).parse_buffer(data)
    assert parsed and len(parsed) == 1
    return parsed[0]


def test_global_position_int():
    t = telemetry.VehicleTelemetry()
    msg = wire(mavlink.MAVLink_global_position_int_message(1234, 452368000, 142031000, 120500, 20500,
                                                           150, -230, 40, 9000))
    telemetry.apply(t, telemetry.decode(msg, 7.5, t))
    assert t.latitude == pytest.approx(45.2368) and t.longitude == pytest.approx(14.2031)
    assert t.altitude_amsl == pytest.approx(120.5) and t.relative_altitude == pytest.approx(20.5)
    assert t.velocity_ned == pytest.approx((1.5, -2.3, 0.4))
    assert t.heading == pytest.approx(math.pi / 2)
    assert t.time_boot_ms == 1234 and t.global_time == 7.5
    unknown = wire(mavlink.MAVLink_global_position_int_message(1, 0, 0, 0, 0, 0, 0, 0, 65535))
    assert telemetry.decode(unknown, 8.0, t)["heading"] is None


def test_local_position_attitude_home():
    t = telemetry.VehicleTelemetry()
    for msg, now in ((mavlink.MAVLink_local_position_ned_message(99, 1.0, 2.0, -3.0, 0.1, 0.2, -0.3), 1.0),
                     (mavlink.MAVLink_attitude_message(5, 0.1, -0.2, 1.5, 0.01, 0.02, 0.03), 2.0),
                     (mavlink.MAVLink_home_position_message(452368000, 142031000, 100250, 0.5, -0.5, 0.0,
                                                            [1, 0, 0, 0], 0, 0, 0), 3.0)):
        telemetry.apply(t, telemetry.decode(wire(msg), now, t))
    assert t.local_position_ned == pytest.approx((1.0, 2.0, -3.0)) and t.local_time == 1.0
    assert t.local_velocity_ned == pytest.approx((0.1, 0.2, -0.3)) and t.local_time_boot_ms == 99
    assert (t.roll, t.pitch, t.yaw) == pytest.approx((0.1, -0.2, 1.5)) and t.attitude_time == 2.0
    assert t.body_rates_frd == pytest.approx((0.01, 0.02, 0.03))
    assert (t.home_latitude, t.home_longitude, t.home_altitude) == pytest.approx((45.2368, 14.2031, 100.25))
    assert t.home_local_ned == pytest.approx((0.5, -0.5, 0.0)) and t.home_time == 3.0


def test_battery_status_wins_over_sys_status_for_five_seconds():
    t = telemetry.VehicleTelemetry()
    battery = wire(mavlink.MAVLink_battery_status_message(0, 0, 0, 0, [4000, 4100, 4200] + [65535] * 7,
                                                          1250, -1, -1, 55))
    telemetry.apply(t, telemetry.decode(battery, 10.0, t))
    assert t.battery_voltage == pytest.approx(12.3) and t.battery_current == pytest.approx(12.5)
    assert t.battery_remaining == pytest.approx(0.55) and t.battery_time == 10.0
    sys_status = wire(mavlink.MAVLink_sys_status_message(7, 6, 5, 0, 11100, -1, -1, 0, 0, 0, 0, 0, 0))
    fields = telemetry.decode(sys_status, 14.0, t)
    assert fields == {"sensors": (7, 6, 5)}  # BATTERY_STATUS 4 s old: its battery stands
    telemetry.apply(t, telemetry.decode(sys_status, 15.5, t))
    assert t.battery_voltage == pytest.approx(11.1) and t.battery_current is None and t.battery_remaining is None
    assert t.sensors == (7, 6, 5)


def test_gps_landed_statustext_and_others():
    t = telemetry.VehicleTelemetry()
    for msg in (mavlink.MAVLink_gps_raw_int_message(0, 3, 0, 0, 0, 65535, 65535, 65535, 65535, 12),
                mavlink.MAVLink_extended_sys_state_message(0, mavlink.MAV_LANDED_STATE_IN_AIR),
                mavlink.MAVLink_statustext_message(mavlink.MAV_SEVERITY_INFO, b"Takeoff detected")):
        telemetry.apply(t, telemetry.decode(wire(msg), 1.0, t))
    assert (t.gps_fix_type, t.satellites) == (3, 12)
    assert t.landed_state == mavlink.MAV_LANDED_STATE_IN_AIR
    assert t.last_status_text == "Takeoff detected"
    assert telemetry.decode(wire(mavlink.MAVLink_timesync_message(0, 5)), 1.0, t) == {}


def test_heartbeat_and_dialect():
    armed = mavlink.MAV_MODE_FLAG_SAFETY_ARMED | mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    hb = wire(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, armed,
                                                px4_custom_mode(6), mavlink.MAV_STATE_ACTIVE, 3))
    assert telemetry.is_autopilot_heartbeat(hb)
    assert dialect_of(hb.autopilot) is Dialect.PX4
    fields = telemetry.heartbeat(hb, (1, 1), Dialect.PX4, 4.0)
    assert fields["armed"] and fields["mode"] is Mode.OFFBOARD and fields["heartbeat_time"] == 4.0
    assert (fields["system_id"], fields["component_id"]) == (1, 1)
    guided = wire(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                                    0, 4, mavlink.MAV_STATE_STANDBY, 3))
    assert dialect_of(guided.autopilot) is Dialect.ARDUPILOT
    fields = telemetry.heartbeat(guided, (1, 1), Dialect.ARDUPILOT, 5.0)
    assert not fields["armed"] and fields["mode"] is Mode.OFFBOARD
    gcs = wire(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
    assert not telemetry.is_autopilot_heartbeat(gcs)
    assert dialect_of(mavlink.MAV_AUTOPILOT_GENERIC) is None


@pytest.mark.parametrize("value", [0, 1, 2, 5, -1, 123456, -(2 ** 31), 2 ** 31 - 1])
def test_px4_integer_parameters_travel_bytewise(value):
    assert px4_int_from_wire(px4_int_to_wire(value)) == value
    assert param_from_wire(Dialect.PX4, param_to_wire(Dialect.PX4, value, True),
                           mavlink.MAV_PARAM_TYPE_INT32) == value
    # ArduPilot: integers as plain floats, both ways
    assert param_to_wire(Dialect.ARDUPILOT, 5, True) == 5.0
    assert param_from_wire(Dialect.ARDUPILOT, 5.0, mavlink.MAV_PARAM_TYPE_INT32) == 5.0
    assert param_from_wire(Dialect.PX4, 2.5, mavlink.MAV_PARAM_TYPE_REAL32) == 2.5
