"""AutopilotSession against the PX4-like vehicle simulator on loopback UDP: arming with
ACK, take-off and landing, OFFBOARD refused before the setpoint stream and accepted after
it, global position targets, command retries and timeouts; and the ArduPilot rules
against a minimal ArduPilot-speaking peer. Link loss: test_mavlink_linkloss.py."""
import math
import threading
import time

import pytest
from mavlink_testlib import FAST, HOST, home_known, Streamer, engaged, wait_until
from pymavlink import mavutil

from mavlink_bridge import frames
from mavlink_bridge.dialect import Dialect, Mode, px4_custom_mode
from mavlink_bridge.link import mavlink

def test_arm_with_ack_and_takeoff(sim_factory, session_factory):
    sim = sim_factory(14601)
    s = session_factory(f"udpout:{HOST}:14601", **FAST)
    assert s.wait_for_heartbeat(3.0), s.events
    assert s.dialect is Dialect.PX4
    assert not s.telemetry().armed
    result = s.arm()
    assert result.accepted and result.attempts == 1, result.describe()
    assert sim.armed
    assert wait_until(lambda: s.telemetry().armed, 5.0)
    assert wait_until(lambda: home_known(s), 3.0)  # take-off is refused until home is known
    # disarm in the air is refused; take-off to 3 m above home then AUTO.LOITER
    result = s.takeoff(3.0)
    assert result.accepted, result.describe()
    assert wait_until(lambda: (s.telemetry().relative_altitude or 0) > 2.8, 8.0)
    assert wait_until(lambda: s.telemetry().mode is Mode.HOLD, 5.0)
    refused = s.disarm()
    assert refused.result == mavlink.MAV_RESULT_DENIED
    t = s.telemetry()
    assert t.home_altitude == pytest.approx(sim.home.altitude, abs=1e-3)
    assert wait_until(lambda: s.telemetry().landed_state == mavlink.MAV_LANDED_STATE_IN_AIR, 5.0)
    # land: AUTO.LAND, touch-down, auto-disarm
    sim.set_param("MPC_LAND_SPEED", 2.0)
    sim.set_param("COM_DISARM_LAND", 0.5)
    result = s.land()
    assert result.accepted, result.describe()
    assert wait_until(lambda: s.telemetry().mode is Mode.LAND, 5.0)
    assert wait_until(lambda: not s.telemetry().armed, 6.0)
    assert sim.state.z == pytest.approx(0.0, abs=0.05)
    assert wait_until(lambda: s.telemetry().landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND, 5.0)


def test_offboard_refused_before_stream_accepted_after(sim_factory, session_factory):
    sim, s = engaged(sim_factory, session_factory, 14602)
    # No stream yet: PX4 refuses OFFBOARD.
    result = s.command_long(mavlink.MAV_CMD_DO_SET_MODE, (1, 6, 0))
    assert result.result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
    assert sim.counters["offboard_rejected"] == 1 and sim.mode_name == "AUTO.LOITER"
    with Streamer(s, velocity_ned=(1.0, 0.0, 0.0), rate=5.0) as st:
        assert s.start_offboard(timeout=5.0), s.events
        entered = time.monotonic()
        assert sim.mode_name == "OFFBOARD"
        # the session streamed >= offboard_warmup (1 s) before asking
        assert entered - st.first >= 1.0
        n0, t0 = sim.counters["setpoints"], time.monotonic()
        time.sleep(1.0)
        rate = (sim.counters["setpoints"] - n0) / (time.monotonic() - t0)
        # the 20 Hz stream although the caller refreshes at 5 Hz (a loaded machine may lose a few)
        assert 10.0 <= rate <= 30.0, rate
        # flying north at about 1 m/s
        assert wait_until(lambda: (s.telemetry().velocity_ned or (0,))[0] > 0.8, 3.0)
        assert sim.state.vy > 0.8 and abs(sim.state.vx) < 0.05


def test_sim_refuses_offboard_for_a_slow_stream(sim_factory):
    sim = sim_factory(14603, start_height=10.0)
    gcs = mavutil.mavlink_connection(f"udpout:{HOST}:14603", source_system=200, source_component=190)
    try:
        for i in range(3):  # 1 Hz for 3 s: below PX4's 2 Hz; the last one older than COM_OF_LOSS_T (1 s)
            gcs.mav.set_position_target_local_ned_send(0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED,
                                                       frames.MASK_VELOCITY_YAW_RATE, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0)
            end = time.monotonic() + (1.0 if i < 2 else 1.6)
            while time.monotonic() < end:  # keep reading: a full socket buffer would drop the ACK
                gcs.recv_match(blocking=True, timeout=0.05)
        gcs.mav.command_long_send(1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, 1, 6, 0, 0, 0, 0, 0)
        ack = gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=2.0)
        assert ack is not None and ack.result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        assert sim.counters["setpoints"] == 3 and sim.mode_name == "AUTO.LOITER"
    finally:
        gcs.close()


def test_global_position_target(sim_factory, session_factory):
    """SET_POSITION_TARGET_GLOBAL_INT (AMSL) flies the aircraft to a geodetic point."""
    sim, s = engaged(sim_factory, session_factory, 14609)
    geo = frames.GeoFrame(sim.home)
    lat, lon, alt = geo.enu_to_global_int((15.0, -10.0, 12.0))
    stop = threading.Event()

    def feed():
        while not stop.is_set():
            s.set_global_position_target(lat, lon, alt, yaw_ned=frames.yaw_enu_to_ned(math.pi / 2))
            stop.wait(0.1)

    feeder = threading.Thread(target=feed, daemon=True)
    feeder.start()
    try:
        assert s.start_offboard(timeout=5.0), s.events
        assert sim.sp_kind == "position"
        assert wait_until(lambda: math.dist((sim.state.x, sim.state.y, sim.state.z), (15.0, -10.0, 12.0)) < 0.5, 12.0)
        assert abs(math.remainder(sim.state.yaw - math.pi / 2, 2 * math.pi)) < 0.05  # facing north
    finally:
        stop.set()
        feeder.join(2.0)


def test_command_retries_and_timeout(sim_factory, session_factory):
    sim = sim_factory(14611, heartbeat_rate=5.0)
    s = session_factory(f"udpout:{HOST}:14611", **{**FAST, "command_timeout": 0.2, "command_retries": 2})
    assert s.wait_for_heartbeat(3.0)
    time.sleep(0.3)  # let the link-up stream requests finish
    sim.set_link(rx=False)  # bridge -> autopilot lost: no command arrives
    t0 = time.monotonic()
    result = s.arm()
    assert result.result is None and result.attempts == 3 and not sim.armed
    # three timeouts of 0.2 s, and not the default 1 s each (3 s); how late depends on the load
    assert 0.55 <= time.monotonic() - t0 < 2.5
    retries = s.stats["command_retries"]
    # the first attempt is lost, a retry gets through (confirmation 1)
    threading.Timer(0.1, lambda: sim.set_link(rx=True)).start()
    result = s.arm()
    assert result.accepted and result.attempts == 2, result.describe()
    assert s.stats["command_retries"] == retries + 1 and sim.armed


class FakeArduCopter:
    """The part of ArduCopter the ArduPilot rules need: heartbeat with its custom mode,
    COMMAND_ACK, and a log of the targets it receives."""

    def __init__(self, port):
        self.conn = mavutil.mavlink_connection(f"udpin:{HOST}:{port}", source_system=1, source_component=1)
        self.mode, self.armed = 5, False  # LOITER
        self.commands, self.targets = [], []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        next_beat = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= next_beat and self.conn.clients:
                base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
                self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                             base, self.mode, mavlink.MAV_STATE_ACTIVE)
                next_beat = now + 0.2
            msg = self.conn.recv_match(blocking=True, timeout=0.02)
            if msg is None:
                continue
            if msg.get_type() == "COMMAND_LONG":
                self.commands.append((msg.command, msg.param1, msg.param2, msg.param7))
                if msg.command == mavlink.MAV_CMD_DO_SET_MODE:
                    self.mode = int(msg.param2)
                elif msg.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
                    self.armed = msg.param1 > 0.5
                self.conn.mav.command_ack_send(msg.command, mavlink.MAV_RESULT_ACCEPTED, 0, 0,
                                               msg.get_srcSystem(), msg.get_srcComponent())
            elif msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
                self.targets.append((time.monotonic(), msg))

    def close(self):
        self._stop.set()
        self._thread.join(2.0)
        self.conn.close()


def test_ardupilot_guided_rules(session_factory):
    copter = FakeArduCopter(14612)
    try:
        s = session_factory(f"udpout:{HOST}:14612", **{**FAST, "setpoint_timeout": 2.2, "ardupilot_refresh": 0.5,
                                                        "request_streams": False})
        assert s.wait_for_heartbeat(3.0)
        assert s.dialect is Dialect.ARDUPILOT and s.telemetry().mode is Mode.HOLD
        # take-off: GUIDED first, then NAV_TAKEOFF with the height relative to home
        assert s.arm().accepted
        assert s.takeoff(12.0).accepted
        assert (mavlink.MAV_CMD_DO_SET_MODE, 1.0, 4.0, 0.0) in copter.commands
        assert (mavlink.MAV_CMD_NAV_TAKEOFF, 0.0, 0.0, 12.0) in copter.commands
        # GUIDED needs no warm-up stream; one target is re-sent every 0.5 s until it is 2.2 s old
        set_at = time.monotonic()
        s.set_velocity_target(frames.enu_to_ned((1.0, 0.0, -0.5)), frames.yaw_rate_enu_to_ned(0.1))
        assert s.start_offboard(timeout=2.0)
        time.sleep(3.0)
        times = [t - set_at for t, _ in copter.targets]
        assert 4 <= len(times) <= 6, times          # at 0, 0.5, ..., 2.0 s
        assert max(times) <= 2.3 and max(b - a for a, b in zip(times, times[1:])) <= 0.6
        msg = copter.targets[0][1]
        assert msg.type_mask == 1479 and msg.coordinate_frame == mavlink.MAV_FRAME_LOCAL_NED
        assert (msg.vx, msg.vy, msg.vz) == pytest.approx((0.0, 1.0, 0.5))   # east, descending
        assert msg.yaw_rate == pytest.approx(-0.1)
        assert s.telemetry().mode is Mode.OFFBOARD and copter.mode == 4
    finally:
        copter.close()


def test_px4_mode_encoding():
    from mavlink_bridge.dialect import mode_from_custom, set_mode_params

    assert px4_custom_mode(6) == 6 << 16
    assert mode_from_custom(Dialect.PX4, px4_custom_mode(4, 5)) is Mode.RETURN
    assert mode_from_custom(Dialect.PX4, px4_custom_mode(6, 0)) is Mode.OFFBOARD
    assert mode_from_custom(Dialect.ARDUPILOT, 4) is Mode.OFFBOARD
    assert set_mode_params(Dialect.ARDUPILOT, Mode.RETURN) == (1.0, 6.0, 0.0)
    assert set_mode_params(Dialect.PX4, Mode.LAND) == (1.0, 4.0, 6.0)
    with pytest.raises(ValueError):
        set_mode_params(Dialect.ARDUPILOT, Mode.TAKEOFF)
