"""The MAVLink bridge node's bookkeeping, out of the node (mavlink_bridge.bridge_state and
the helpers the node calls in captures, clock_sync, engage_driver, node_config)."""
import dataclasses
import math
import threading

import numpy as np
import pytest

from mavlink_bridge import bridge_state, captures, frames
from mavlink_bridge.clock_sync import BootClockSync
from mavlink_bridge.engage import EngageConfig, EngageSequence
from mavlink_bridge.engage_driver import EngageDriver
from mavlink_bridge.link import mavlink
from mavlink_bridge.node_config import complete_session_config
from mavlink_bridge.session import CommandResult, SessionConfig
from mavlink_bridge.setpoint_gate import SetpointGate
from mavlink_bridge.telemetry import VehicleTelemetry
from sar_common.frames import yaw_quaternion
from sar_common.geodesy import GeoAnchor
from sar_common.grid import GridSpec
from sar_common.presets import uav_limits

BASE_LINK = "uav0/base_link"
ANCHOR = GeoAnchor(47.397742, 8.545594, 488.0)


def home(anchor: GeoAnchor = ANCHOR) -> VehicleTelemetry:
    return dataclasses.replace(VehicleTelemetry(), home_latitude=anchor.latitude, home_longitude=anchor.longitude,
                               home_altitude=anchor.altitude)


def state(position=(0.0, 0.0, 50.0), yaw: float = 0.0, velocity=(0.0, 0.0, 0.0), yaw_rate: float = 0.0) -> frames.EnuState:
    return frames.EnuState(np.array(position, dtype=float), np.array(velocity, dtype=float), yaw, yaw_rate,
                           yaw_quaternion(yaw), (0.0, 0.0, yaw_rate))


def ready_gate(ground: float = 0.0) -> SetpointGate:
    """A guard over a 400 m square flight area, ceiling 120 m, minimum 20 m over flat terrain."""
    gate = SetpointGate(uav_limits("matrice_210_v2"), margin=5.0, horizon_s=0.5)
    square = np.array([[-200.0, -200.0], [200.0, -200.0], [200.0, 200.0], [-200.0, 200.0]])
    gate.set_search_area(square, 120.0, 20.0)
    grid = GridSpec(-250.0, -250.0, 10.0, 50, 50)
    gate.set_terrain(grid, np.full(grid.shape, ground))
    return gate


# --- map anchor and state ----------------------------------------------------------------
def test_home_anchors_until_the_search_area_and_never_after():
    anchor = bridge_state.MapAnchor()
    assert anchor.frame() == (None, "")
    assert anchor.set_home(home())
    geo, source = anchor.frame()
    assert source == bridge_state.HOME_POSITION and geo.anchor == ANCHOR
    # the search area replaces home, and reports a change only when the anchor moves
    assert anchor.set_search_area(GeoAnchor(47.0, 8.0, 400.0))
    assert not anchor.set_search_area(GeoAnchor(47.0, 8.0, 400.0))
    assert anchor.set_search_area(ANCHOR)
    assert not anchor.set_home(home(GeoAnchor(10.0, 10.0, 0.0)))
    geo, source = anchor.frame()
    assert source == bridge_state.SEARCH_AREA and geo.anchor == ANCHOR


def test_state_is_fresh_for_state_max_age_only():
    anchor = bridge_state.MapAnchor()
    assert anchor.fresh_state(0.0) is None
    s = state()
    anchor.set_state(s, 100.0)
    np.testing.assert_array_equal(anchor.fresh_state(100.0 + bridge_state.STATE_MAX_AGE).position, s.position)
    assert anchor.fresh_state(100.0 + bridge_state.STATE_MAX_AGE + 1e-3) is None
    # freshness counts from the receipt, however old the sample (a clock offset still settling)
    anchor.set_state(s, 200.0, taken=150.0)
    assert anchor.fresh_state(200.5) is not None and anchor.fresh_state(201.1) is None


def test_state_is_dead_reckoned_from_when_it_was_taken():
    anchor = bridge_state.MapAnchor()
    s = state((10.0, 20.0, 50.0), yaw=math.pi - 0.1, velocity=(8.0, -2.0, -1.0), yaw_rate=0.4)
    anchor.set_state(s, received=100.2, taken=100.0)   # 0.2 s on the link and in the reader
    now = anchor.fresh_state(100.5)
    np.testing.assert_allclose(now.position, [14.0, 19.0, 49.5])
    assert now.yaw == pytest.approx(math.pi - 0.1 + 0.2 - 2 * math.pi)   # wrapped
    np.testing.assert_allclose(now.velocity, s.velocity)
    # by at most STATE_MAX_AGE (a sample stamped far in the past is not flown on and on)
    anchor.set_state(s, received=100.0, taken=90.0)
    np.testing.assert_allclose(anchor.fresh_state(100.5).position[:2], [10.0 + 8.0 * bridge_state.STATE_MAX_AGE,
                                                                         20.0 - 2.0 * bridge_state.STATE_MAX_AGE])
    # a stamp ahead of the receipt is taken at the receipt: never reckoned backwards
    anchor.set_state(s, received=100.0, taken=100.3)
    np.testing.assert_allclose(anchor.fresh_state(100.0).position, s.position)


def test_guard_brakes_earlier_on_telemetry_that_is_older():
    """8 m/s towards the fence (x = 200, margin 5): accepted from the sample's position, but
    braked where the aircraft is once the sample is 0.6 s old (4.8 m further on)."""
    anchor = bridge_state.MapAnchor()
    gate = ready_gate()
    brake = abs(uav_limits("matrice_210_v2").horizontal_accel_min)
    reach = 8.0 * 0.5 + 8.0 ** 2 / (2.0 * brake)            # the guard's hold-then-brake distance
    x = 195.0 - reach - 1.0                                 # the stop point 1 m inside the fence
    anchor.set_state(state((x, 0.0, 50.0), velocity=(8.0, 0.0, 0.0)), received=10.0, taken=10.0)
    out = bridge_state.guard_setpoint(gate, "map", BASE_LINK, (8.0, 0.0, 0.0), 0.0, anchor.fresh_state(10.0))
    np.testing.assert_allclose(out.velocity_ned, [0.0, 8.0, 0.0])
    assert not out.warnings
    out = bridge_state.guard_setpoint(gate, "map", BASE_LINK, (8.0, 0.0, 0.0), 0.0, anchor.fresh_state(10.6))
    assert out.velocity_ned[1] < 8.0 and any("geofence" in w for w in out.warnings)


def test_anchor_is_safe_across_threads():
    anchor = bridge_state.MapAnchor()
    homes = []
    barrier = threading.Barrier(8)

    def race(i: int) -> None:
        barrier.wait()
        if anchor.set_home(home(GeoAnchor(47.0 + i * 1e-3, 8.0, 400.0))):
            homes.append(i)

    threads = [threading.Thread(target=race, args=(i,)) for i in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=10.0)
    assert len(homes) == 1  # exactly one home wins
    assert anchor.frame()[0].anchor.latitude == pytest.approx(47.0 + homes[0] * 1e-3)


# --- counters and logs ------------------------------------------------------------------
def test_drops_are_counted_every_time_and_logged_at_a_falling_rate():
    counters = bridge_state.Counters()
    assert set(counters.counts) == set(bridge_state.COUNTERS) and not any(counters.counts.values())
    logged = [n for n in (counters.drop("no heading") for _ in range(100)) if n is not None]
    assert counters.counts["setpoints_dropped"] == 100
    assert logged[:3] == [1, 2, 3] and len(logged) < 20 and logged == sorted(logged)
    # each reason has its own count; another counter counts its own drops
    assert counters.drop("failed image", "captures_dropped") == 1
    assert counters.counts["captures_dropped"] == 1 and counters.counts["setpoints_dropped"] == 100
    with pytest.raises(KeyError):
        counters.drop("x", "no_such_counter")


def test_prearm_logs_each_new_set_of_reasons_once_and_the_pass_after_a_failure():
    record = bridge_state.PrearmRecord()
    assert record.record([]) is None  # passing from the start: nothing to say
    assert record.record(["no GPS", "no home"]) == ("warn", "not arming, pre-arm checks fail: no GPS; no home")
    assert record.reasons == ["no GPS", "no home"]
    assert record.record(["no GPS", "no home"]) is None
    assert record.record(["no home"]) == ("warn", "not arming, pre-arm checks fail: no home")
    assert record.record([]) == ("info", "pre-arm checks pass")
    assert record.reasons == [] and record.record([]) is None


# --- setpoints through the guard --------------------------------------------------------
def test_map_setpoint_inside_the_limits_becomes_the_same_ned_velocity():
    gate = ready_gate()
    out = bridge_state.guard_setpoint(gate, "map", BASE_LINK, (1.0, 2.0, 0.5), 0.1, state())
    assert out.drop == "" and not out.warnings
    np.testing.assert_allclose(out.velocity_ned, [2.0, 1.0, -0.5])
    assert out.yaw_rate_ned == pytest.approx(-0.1)
    out = bridge_state.guard_setpoint(gate, "", BASE_LINK, (1.0, 2.0, 0.5), 0.1, state())
    np.testing.assert_allclose(out.velocity_ned, [2.0, 1.0, -0.5])


def test_base_link_setpoint_is_rotated_by_the_heading_and_needs_one():
    gate = ready_gate()
    out = bridge_state.guard_setpoint(gate, BASE_LINK, BASE_LINK, (1.0, 0.0, 0.0), 0.0, state(yaw=math.pi / 2))
    np.testing.assert_allclose(out.velocity_ned, [1.0, 0.0, 0.0], atol=1e-9)  # forward = north
    out = bridge_state.guard_setpoint(gate, BASE_LINK, BASE_LINK, (1.0, 0.0, 0.0), 0.0, None)
    assert out.drop == "base_link setpoint without a current heading" and not out.bad_frame
    assert gate.checked == 1  # a dropped setpoint never reaches the guard


def test_wrong_frame_and_missing_limits_are_dropped():
    out = bridge_state.guard_setpoint(ready_gate(), "odom", BASE_LINK, (1.0, 0.0, 0.0), 0.0, state())
    assert out.bad_frame and "odom" in out.drop
    empty = SetpointGate(uav_limits("matrice_210_v2"), margin=5.0, horizon_s=0.5)
    out = bridge_state.guard_setpoint(empty, "map", BASE_LINK, (1.0, 0.0, 0.0), 0.0, state())
    assert not out.bad_frame and out.drop.startswith("no search area / terrain yet")


def test_guard_interventions_are_applied_and_reported():
    gate = ready_gate(ground=0.0)
    # 15 m over the ground (5 m under the minimum) a descent is turned into a climb
    out = bridge_state.guard_setpoint(gate, "map", BASE_LINK, (0.0, 0.0, -2.0), 0.0, state((0.0, 0.0, 15.0)))
    assert out.drop == "" and out.velocity_ned[2] < 0.0  # NED: up is negative
    assert len(out.warnings) >= 1 and all(w.startswith("guard '") for w in out.warnings)
    assert any("min_height" in w for w in out.warnings)
    # without a position the guard hovers (and says so)
    out = bridge_state.guard_setpoint(gate, "map", BASE_LINK, (3.0, 0.0, 0.0), 0.0, None)
    np.testing.assert_allclose(out.velocity_ned, [0.0, 0.0, 0.0], atol=1e-9)


# --- telemetry out ----------------------------------------------------------------------
def test_battery_readings_and_fix():
    t = VehicleTelemetry()
    voltage, current, percentage, present = bridge_state.battery_readings(t)
    assert math.isnan(voltage) and math.isnan(current) and math.isnan(percentage) and not present
    t = dataclasses.replace(t, battery_voltage=22.2, battery_current=12.5, battery_remaining=0.8)
    assert bridge_state.battery_readings(t) == (pytest.approx(22.2), pytest.approx(-12.5), pytest.approx(0.8), True)
    assert bridge_state.gps_fix(VehicleTelemetry())  # no GPS_RAW_INT: the estimate counts as a fix
    assert not bridge_state.gps_fix(dataclasses.replace(t, gps_fix_type=mavlink.GPS_FIX_TYPE_NO_FIX))
    assert bridge_state.gps_fix(dataclasses.replace(t, gps_fix_type=mavlink.GPS_FIX_TYPE_2D_FIX))


def test_clock_step_notes_first_as_info_then_as_warnings():
    sync = BootClockSync()
    sync.sample_time(10.0, 1000.0)
    level, text = sync.take_step_note()
    assert level == "info" and text.startswith("autopilot clock offset set to 990.000000 s: first sample")
    assert sync.take_step_note() is None
    sync.sample_time(0.5, 1001.0)  # boot time went back: a reboot
    level, text = sync.take_step_note()
    assert level == "warn" and "reboot" in text


# --- captures ---------------------------------------------------------------------------
def image(result: int = 1, index: int = 3, lat: int = 473977420, alt: int = 538000):
    return mavlink.MAVLink_camera_image_captured_message(
        0, 0, 0, lat, 85455940, alt, 50000, list(yaw_quaternion(0.3)), index, result, b"")


def test_capture_placement_and_its_rejections():
    geo = frames.GeoFrame(ANCHOR)
    position, yaw = captures.place(image(), geo, True, False)
    np.testing.assert_allclose(position, [0.0, 0.0, 50.0], atol=0.05)
    assert math.isfinite(yaw)
    for args, why in (((None, True, False), "no search area yet"), ((geo, False, False), "no search area yet"),
                      ((geo, True, True), "taken on the ground")):
        with pytest.raises(captures.CaptureRejected, match=why):
            captures.place(image(), *args)
    with pytest.raises(captures.CaptureRejected, match="the autopilot reports image 7 failed"):
        captures.place(image(result=0, index=7), geo, True, False)


# --- parameters and services ------------------------------------------------------------
def test_session_config_takes_the_signing_key_and_names_bad_parameters(tmp_path):
    key = tmp_path / "key"
    key.write_text("ab" * 32)
    cfg = complete_session_config(SessionConfig(), str(key))
    assert cfg.signing_key == bytes([0xAB]) * 32
    assert complete_session_config(SessionConfig(), "").signing_key is None
    with pytest.raises(ValueError, match="parameter 'signing_key_file'"):
        complete_session_config(SessionConfig(), str(tmp_path / "missing"))
    with pytest.raises(ValueError, match="MAVLink parameters"):
        complete_session_config(SessionConfig(setpoint_rate=-1.0), "")


def test_takeoff_is_refused_while_a_sequence_runs():
    sequence = EngageSequence(EngageConfig(auto_engage=False))
    driver = EngageDriver(sequence, session=None, preflight=lambda: True, log=lambda level, text: None)
    started, _ = driver.begin_takeoff()
    assert started
    ok, message = driver.takeoff()  # a second one while the first has not run
    assert not ok and message.startswith("the arm / take-off / engage sequence is running (")


def test_service_replies_and_the_startup_line():
    from mavlink_bridge import bridge_status
    from mavlink_bridge.node_config import BridgeConfig

    denied = CommandResult(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_RESULT_DENIED, 1, 0.1)
    accepted = CommandResult(mavlink.MAV_CMD_NAV_LAND, mavlink.MAV_RESULT_ACCEPTED, 1, 0.1)
    assert bridge_state.command_reply(denied, "arm") == (False, denied.describe())
    assert bridge_state.command_reply(accepted, "land") == (True, accepted.describe())
    assert bridge_state.command_reply(True, "hold") == (True, "hold")
    assert bridge_state.command_reply(False, "hold") == (False, "hold")
    text = bridge_status.startup_text(BridgeConfig(uav_id="uav3"), SessionConfig())
    assert text.startswith("uav3: MAVLink udpin:0.0.0.0:14540 (dialect ") and "signing off" in text
    assert text.endswith("auto_engage True")
