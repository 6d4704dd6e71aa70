"""The MAVLink bridge node's logic out of the node, without rclpy: the operator's services
(mavlink_bridge.commands), capture intake, position stamps, the status report and its
triggers, the log dispatch and the battery / fix messages (mavlink_bridge.telemetry_msgs)."""
from __future__ import annotations

import dataclasses
import math
import subprocess
import sys

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from sensor_msgs.msg import BatteryState, NavSatFix, NavSatStatus

from mavlink_bridge import bridge_state, bridge_status, captures, frames, telemetry_msgs
from mavlink_bridge.clock_sync import PositionStamps
from mavlink_bridge.commands import OperatorCommands
from mavlink_bridge.dialect import Mode
from mavlink_bridge.link import mavlink
from mavlink_bridge.session import AutopilotSession, CommandResult, SessionConfig
from mavlink_bridge.setpoint_gate import NO_LIMITS
from mavlink_bridge.telemetry import VehicleTelemetry
from sar_common.frames import yaw_quaternion
from sar_common.geodesy import GeoAnchor

ANCHOR = GeoAnchor(47.397742, 8.545594, 488.0)


def test_these_parts_need_no_rclpy():
    code = ("import sys; import mavlink_bridge.commands, mavlink_bridge.captures, mavlink_bridge.clock_sync, "
            "mavlink_bridge.bridge_status, mavlink_bridge.bridge_state, mavlink_bridge.telemetry_msgs; "
            "sys.exit('rclpy' in sys.modules)")
    assert subprocess.run([sys.executable, "-c", code], timeout=120).returncode == 0


# --- services -----------------------------------------------------------------------------
class FakeSession:
    def __init__(self, offboard: bool = True) -> None:
        self.calls: list[object] = []
        self._offboard = offboard

    def _result(self, name: str, command: int, result: int) -> CommandResult:
        self.calls.append(name)
        return CommandResult(command, result, 1, 0.1)

    def arm(self) -> CommandResult:
        return self._result("arm", mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_RESULT_DENIED)

    def disarm(self) -> CommandResult:
        return self._result("disarm", mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_RESULT_ACCEPTED)

    def land(self) -> CommandResult:
        return self._result("land", mavlink.MAV_CMD_NAV_LAND, mavlink.MAV_RESULT_ACCEPTED)

    def set_mode(self, mode: Mode) -> CommandResult:
        self.calls.append(mode)
        return CommandResult(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_RESULT_ACCEPTED, 1, 0.1)

    def return_to_launch(self) -> bool:
        self.calls.append("return")
        return False

    def start_offboard(self) -> bool:
        self.calls.append("offboard")
        return self._offboard


class FakeEngage:
    def __init__(self, session: FakeSession) -> None:
        self.session = session

    def abort(self, reason: str) -> None:
        self.session.calls.append(f"abort: {reason}")

    def takeoff(self) -> tuple[bool, str]:
        self.session.calls.append("takeoff")
        return True, "took off"


def test_operator_commands_answer_and_end_a_launch_sequence_first():
    s = FakeSession()
    cmd = OperatorCommands(s, FakeEngage(s))
    ok, message = cmd.arm(True)
    assert not ok and message == CommandResult(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_RESULT_DENIED,
                                               1, 0.1).describe()
    assert cmd.arm(False)[0] and s.calls == ["arm", "disarm"]
    s.calls.clear()
    assert cmd.land()[0] and s.calls == ["abort: land commanded", "land"]
    s.calls.clear()
    assert cmd.hold()[0] and s.calls == ["abort: hold commanded", Mode.HOLD]
    s.calls.clear()
    assert cmd.return_to_launch() == (False, "return") and s.calls == ["abort: return commanded", "return"]
    s.calls.clear()
    assert cmd.takeoff() == (True, "took off") and s.calls == ["takeoff"]  # the driver aborts nothing
    assert cmd.engage() == (True, "in offboard")
    refused = FakeSession(offboard=False)
    assert OperatorCommands(refused, FakeEngage(refused)).engage() == (
        False, "could not enter offboard (is the stack sending setpoints?)")


# --- captures -----------------------------------------------------------------------------
def image(index: int, result: int = 1, time_utc: int = 0):
    return mavlink.MAVLink_camera_image_captured_message(
        0, time_utc, 0, 473977420, 85455940, 538000, 50000, list(yaw_quaternion(0.3)), index, result, b"")


def test_capture_intake_counts_gaps_drops_repeats_and_places_new_reports():
    geo = frames.GeoFrame(ANCHOR)
    images = captures.ImageIndices()
    got = captures.intake(images, image(3), geo, True, False)
    position, yaw = captures.place(image(3), geo, True, False)
    assert got.missed == 0 and not got.rejected and got.yaw == yaw
    np.testing.assert_array_equal(got.position, position)
    np.testing.assert_allclose(got.position, [0.0, 0.0, 50.0], atol=0.05)
    assert captures.intake(images, image(3), geo, True, False).position is None  # a repeat
    got = captures.intake(images, image(6), geo, True, False)
    assert got.missed == 2 and got.position is not None
    assert got.missed_text == "2 image(s) before #6 never reached the bridge: their coverage is not accounted"
    got = captures.intake(images, image(7, result=0), geo, True, False)
    assert got.position is None and got.rejected == "the autopilot reports image 7 failed"
    got = captures.intake(images, image(8), None, False, False)
    assert got.position is None and got.rejected.startswith("no search area yet")
    got = captures.intake(images, image(9), geo, True, True)
    assert got.position is None and got.rejected == "taken on the ground"
    # a rejected report is still seen: its repeat is no new report
    assert captures.intake(images, image(9), geo, True, False) == captures.Intake(9)


def test_capture_time_is_the_simulated_time_when_it_runs():
    now = 1_800_000_000.0
    assert captures.capture_time(int((now - 1.0) * 1e6), now, None) == pytest.approx(now - 1.0)
    assert captures.capture_time(0, now, None) == now  # no GPS time on the autopilot
    assert captures.capture_time(int((now - 1.0) * 1e6), now, 42.5) == 42.5


# --- position stamps ----------------------------------------------------------------------
def test_position_stamps_move_samples_onto_the_ros_clock_with_a_held_offset():
    stamps = PositionStamps(rate=0.0)
    assert stamps.last_taken == -float("inf")
    reads: list[float] = []

    def offset(value: float):
        def read() -> float:
            reads.append(value)
            return value
        return read

    stamp, note = stamps.take(10.0, 1000.0, offset(-900.0))
    assert stamp == pytest.approx(100.0) and note[0] == "info" and "first sample" in note[1]
    # the same sample again: not published, and the clocks are not read; it was still taken
    # then (what the guard dead-reckons from), on the monotonic clock
    assert stamps.take(10.0, 1000.5, offset(-800.0)) == (None, None) and reads == [-900.0]
    assert stamps.last_taken == pytest.approx(1000.0)
    # jitter of the clock reading within the tolerance keeps the held offset
    stamp, note = stamps.take(10.1, 1000.1, offset(-900.01))
    assert stamp == pytest.approx(100.1) and note is None
    # a ROS clock step (simulated time) is taken over
    stamp, _ = stamps.take(10.2, 1000.2, offset(-990.0))
    assert stamp == pytest.approx(10.2)
    stamp, note = stamps.take(0.5, 1000.3, offset(-990.0))  # boot time back: a reboot, logged as a warning
    assert note[0] == "warn" and "reboot" in note[1]


# --- status -------------------------------------------------------------------------------
class FakeConnection:
    """What the session reads of a pymavlink connection for its status: the signing counters."""

    def __init__(self) -> None:
        self.mav = mavlink.MAVLink(None)


def test_status_report_reads_the_telemetry_once_for_level_message_id_and_values():
    session = AutopilotSession(FakeConnection(), SessionConfig())
    session._telemetry = dataclasses.replace(VehicleTelemetry(), system_id=3, component_id=1)
    facts = bridge_status.BridgeFacts("", type("Gate", (), {"ready": False, "total_interventions": 0,
                                                           "counts": {NO_LIMITS: 4, "ceiling": 2}})(),
                                      False, [], "off", "", {"setpoints_received": 5})
    level, message, hardware_id, values = bridge_status.report(session, facts, NO_LIMITS)
    t = session.telemetry()
    assert (level, message) == bridge_status.summary(session, t, facts) == (
        bridge_status.ERROR, "no heartbeat from the autopilot")
    assert hardware_id == "mavlink:3/1"
    assert values == bridge_status.values(session, t, facts, NO_LIMITS)
    assert values["setpoints_received"] == "5" and values["guard_ceiling"] == "2"
    assert f"guard_{NO_LIMITS}" not in values


def test_status_triggers():
    triggers = bridge_status.StatusTriggers()
    assert triggers.on_event("warn", "x") and triggers.on_event("error", "x")
    assert triggers.on_event("info", "mode OFFBOARD") and triggers.on_event("info", "link back")
    assert not triggers.on_event("info", "home position received")
    assert triggers.on_heartbeat(False, Mode.HOLD)
    assert not triggers.on_heartbeat(False, Mode.HOLD)
    assert triggers.on_heartbeat(True, Mode.HOLD) and triggers.on_heartbeat(True, Mode.OFFBOARD)


def test_area_text():
    assert bridge_status.area_text(ANCHOR, 4, 120.0, 20.0) == (
        "map anchored at the search area (47.3977420, 8.5455940, 488.00 m); geofence 4 vertices, "
        "ceiling 120.0 m, h_min 20.0 m")


def test_log_at_uses_one_method_per_level():
    logged: list[tuple[str, str]] = []
    logger = type("Logger", (), {name: (lambda self, text, name=name: logged.append((name, text)))
                                 for name in ("error", "warning", "info")})()
    for level in ("error", "warn", "info", "debug"):
        bridge_state.log_at(logger, level, level)
    assert logged == [("error", "error"), ("warning", "warn"), ("info", "info"), ("info", "debug")]


# --- battery and fix ----------------------------------------------------------------------
def test_battery_state_message():
    stamp = Time(sec=12, nanosec=5)
    t = dataclasses.replace(VehicleTelemetry(), battery_voltage=22.2, battery_current=12.5, battery_remaining=0.8)
    msg = telemetry_msgs.battery_state(t, stamp, "uav0/base_link")
    assert msg.header.stamp == stamp and msg.header.frame_id == "uav0/base_link"
    assert (msg.voltage, msg.current, msg.percentage, msg.present) == (
        pytest.approx(22.2), pytest.approx(-12.5), pytest.approx(0.8), True)
    assert all(math.isnan(v) for v in (msg.charge, msg.capacity, msg.design_capacity, msg.temperature))
    assert msg.power_supply_status == BatteryState.POWER_SUPPLY_STATUS_DISCHARGING
    assert msg.power_supply_technology == BatteryState.POWER_SUPPLY_TECHNOLOGY_LIPO
    assert not telemetry_msgs.battery_state(VehicleTelemetry(), stamp, "f").present


def test_fix_message_is_made_once_and_updated():
    fix = telemetry_msgs.new_fix("uav0/base_link")
    assert fix.header.frame_id == "uav0/base_link" and fix.status.service == NavSatStatus.SERVICE_GPS
    assert fix.position_covariance_type == NavSatFix.COVARIANCE_TYPE_UNKNOWN
    t = dataclasses.replace(VehicleTelemetry(), latitude=47.1, longitude=8.2, altitude_amsl=530.5,
                            gps_fix_type=mavlink.GPS_FIX_TYPE_3D_FIX)
    assert telemetry_msgs.update_fix(fix, t, Time(sec=3)) is fix
    assert (fix.latitude, fix.longitude, fix.altitude) == (47.1, 8.2, 530.5)
    assert fix.header.stamp == Time(sec=3) and fix.status.status == NavSatStatus.STATUS_FIX
    telemetry_msgs.update_fix(fix, dataclasses.replace(t, gps_fix_type=mavlink.GPS_FIX_TYPE_NO_FIX), Time(sec=4))
    assert fix.status.status == NavSatStatus.STATUS_NO_FIX and fix.header.stamp == Time(sec=4)


def test_bracketed_offset_ignores_a_pause_between_the_two_reads():
    from mavlink_bridge.clock_sync import bracketed_offset

    # b runs at a - 5 s; the first bracket holds a 25 ms pause (the process descheduled)
    b_reads = iter([100.000, 100.025, 100.030, 100.03001])
    a_reads = iter([105.000, 105.030])
    assert bracketed_offset(lambda: next(a_reads), lambda: next(b_reads)) == pytest.approx(5.0 - 0.000005)
    # plain a - b with the pause: 25 ms off; every bracket wide: the narrowest, at its middle
    b_wide = iter([0.0, 0.030, 1.0, 1.010, 2.0, 2.020])
    a_wide = iter([5.025, 6.005, 7.010])
    assert bracketed_offset(lambda: next(a_wide), lambda: next(b_wide)) == pytest.approx(5.0)
