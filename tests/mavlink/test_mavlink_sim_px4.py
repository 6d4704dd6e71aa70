"""The vehicle simulator behaves as PX4 does where MAVSDK and GCSs rely on it: OFFBOARD
once a setpoint arrived within COM_OF_LOSS_T (MAVSDK: one setpoint, start(), stream);
SYS_STATUS with the pre-arm bit; routing between its links; positions stamped with the
physics step they come from."""
import math
import time

from mavlink_testlib import HOST, wait_until
from wait_testlib import scaled
from pymavlink import mavutil

from mavlink_bridge import frames
from mavlink_bridge.link import mavlink


def _gcs(port, sysid=200, comp=190):
    return mavutil.mavlink_connection(f"udpout:{HOST}:{port}", source_system=sysid, source_component=comp)


def _ack(conn, command, timeout=3.0):
    deadline = time.monotonic() + scaled(timeout)
    while time.monotonic() < deadline:
        msg = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.1)
        if msg is not None and msg.command == command:
            return msg
    return None


def _setpoint(conn):
    conn.mav.set_position_target_local_ned_send(0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, frames.MASK_VELOCITY_YAW_RATE,
                                                0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)


def test_offboard_after_one_setpoint_refused_after_a_stale_one(sim_factory):
    sim = sim_factory(14650, start_height=10.0, params={"COM_OF_LOSS_T": 1.0})
    gcs = _gcs(14650)
    try:
        gcs.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        _setpoint(gcs)                       # one setpoint, then start(): accepted
        gcs.mav.command_long_send(1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, 1, 6, 0, 0, 0, 0, 0)
        ack = _ack(gcs, mavlink.MAV_CMD_DO_SET_MODE)
        assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED
        assert sim.mode_name == "OFFBOARD"
        # no stream after it: the offboard-loss failsafe after COM_OF_LOSS_T
        assert wait_until(lambda: sim.mode_name == "AUTO.LOITER", 4.0)
        # a setpoint older than COM_OF_LOSS_T is no proof of life
        assert wait_until(lambda: sim.sp_last is not None and time.monotonic() - sim.sp_last > 1.3, 3.0)
        gcs.mav.command_long_send(1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, 1, 6, 0, 0, 0, 0, 0)
        ack = _ack(gcs, mavlink.MAV_CMD_DO_SET_MODE)
        assert ack is not None and ack.result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
    finally:
        gcs.close()


def test_sys_status_reports_prearm_checks_passed(sim_factory):
    sim_factory(14651)
    gcs = _gcs(14651)
    try:
        gcs.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        msg = gcs.recv_match(type="SYS_STATUS", blocking=True, timeout=5.0)
        assert msg is not None
        bit = mavlink.MAV_SYS_STATUS_PREARM_CHECK
        assert msg.onboard_control_sensors_present & bit and msg.onboard_control_sensors_enabled & bit
        assert msg.onboard_control_sensors_health & bit
    finally:
        gcs.close()


def test_routes_between_its_links(sim_factory):
    """A companion on one link and a GCS on the other hear each other through it, as
    through PX4; a command for the autopilot itself is not forwarded."""
    from sim_uav.px4_sim import VehicleSim

    sim = VehicleSim([f"udpin:{HOST}:14652", f"udpin:{HOST}:14653"], telemetry_rate=10.0).start()
    companion, gcs = _gcs(14652, 1, 191), _gcs(14653, 255, 190)
    try:
        for conn, kind in ((companion, mavlink.MAV_TYPE_ONBOARD_CONTROLLER), (gcs, mavlink.MAV_TYPE_GCS)):
            conn.mav.heartbeat_send(kind, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)

        def heard(conn, pred, timeout=3.0):
            deadline = time.monotonic() + scaled(timeout)
            while time.monotonic() < deadline:
                m = conn.recv_match(blocking=True, timeout=0.1)
                if m is not None and pred(m):
                    return m
            return None

        for conn in (companion, gcs):  # the simulator greets each peer once it knows its address
            assert heard(conn, lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1) is not None
        companion.mav.heartbeat_send(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        assert heard(gcs, lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 191) is not None
        gcs.mav.command_long_send(1, 191, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0)
        got = heard(companion, lambda m: m.get_type() == "COMMAND_LONG" and m.get_srcSystem() == 255)
        assert got is not None and got.target_component == 191
        assert sim.counters["forwarded"] > 0
        gcs.mav.command_long_send(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0)
        assert heard(gcs, lambda m: m.get_type() == "AUTOPILOT_VERSION") is not None
        assert heard(companion, lambda m: m.get_type() == "COMMAND_LONG", timeout=0.5) is None
    finally:
        companion.close()
        gcs.close()
        sim.stop()


def test_positions_carry_their_physics_time(sim_factory):
    """Telemetry at 30 Hz from 50 Hz physics: each GLOBAL_POSITION_INT is stamped with the
    step it reports, so position / time differences give the true climb rate (with send
    times they read up to 1.2 x too fast or 0.6 x too slow)."""
    sim = sim_factory(14654, telemetry_rate=30.0, params={"MPC_TKO_SPEED": 3.0})
    gcs = _gcs(14654)
    try:
        gcs.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        gcs.mav.command_long_send(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        assert _ack(gcs, mavlink.MAV_CMD_COMPONENT_ARM_DISARM).result == mavlink.MAV_RESULT_ACCEPTED
        gcs.mav.command_long_send(1, 1, mavlink.MAV_CMD_NAV_TAKEOFF, 0, -1, 0, 0, math.nan, math.nan, math.nan,
                                  sim.home.altitude + 40.0)
        assert _ack(gcs, mavlink.MAV_CMD_NAV_TAKEOFF).result == mavlink.MAV_RESULT_ACCEPTED
        samples = []
        deadline = time.monotonic() + 4.0
        while time.monotonic() < deadline:
            m = gcs.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=0.1)
            if m is not None:
                samples.append((m.time_boot_ms, m.relative_alt * 1e-3))
        climbing = [(t, z) for t, z in samples if z > 1.0]
        assert len(climbing) > 40, samples[-5:]
        rates = []
        for (t0, z0), (t1, z1) in zip(climbing, climbing[1:]):
            if t1 > t0:
                dt = (t1 - t0) * 1e-3
                assert abs(dt / 0.02 - round(dt / 0.02)) < 0.06, dt   # whole physics steps
                rates.append((z1 - z0) / dt)
        assert max(rates) <= 3.0 * 1.03 + 0.06, max(rates)              # never faster than it climbs
        assert min(rates[len(rates) // 2:]) >= 3.0 * 0.9, rates         # steady climb reads steady
    finally:
        gcs.close()
