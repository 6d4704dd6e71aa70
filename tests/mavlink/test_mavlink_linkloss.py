"""Link loss in both directions, at the protocol layer against the vehicle simulator:
the ROS side going silent (stream stops, the autopilot's offboard-loss failsafe acts),
the autopilot's heartbeat lost and back (recovery policies hold, return, resume), the
uplink lost while streaming, and a pilot override."""
import math
import time

import pytest
from mavlink_testlib import HOST, Streamer, engaged, wait_until
from pymavlink import mavutil

from mavlink_bridge.link import mavlink
from sim_uav.px4_sim import PX4_MAIN_AUTO, SUB_LOITER, SUB_RTL


@pytest.mark.parametrize("action, mode", [(5, "AUTO.LOITER"), (4, "AUTO.LAND")])
def test_offboard_failsafe_when_the_stream_stops(sim_factory, session_factory, action, mode):
    port = 14604 if action == 5 else 14605
    sim, s = engaged(sim_factory, session_factory, port)
    sim.set_param("COM_OBL_RC_ACT", action)
    with Streamer(s, velocity_ned=(0.0, 2.0, 0.0), rate=10.0) as st:
        assert s.start_offboard(timeout=5.0), s.events
        time.sleep(0.5)
    # the ROS side goes silent
    assert wait_until(lambda: not s.streaming, 5.0)
    assert time.monotonic() - st.last >= 0.3           # setpoint_timeout 0.3 s
    assert wait_until(lambda: sim.mode_name == mode, 5.0), sim.mode_name
    assert sim.counters["offboard_failsafes"] == 1
    assert wait_until(lambda: bool(s.suspended_reason), 5.0)
    assert "failsafe" in s.suspended_reason and not s.want_control
    assert s.stats["stream_stops"] == 1
    # nothing streamed after the stop
    n = sim.counters["setpoints"]
    time.sleep(0.5)
    assert sim.counters["setpoints"] == n
    if action == 5:
        assert wait_until(lambda: math.hypot(sim.state.vx, sim.state.vy) < 0.3, 4.0)  # holds
    else:
        assert wait_until(lambda: sim.state.vz < -0.5, 3.0)  # descends


@pytest.mark.parametrize("policy, port, mode", [("hold", 14606, (PX4_MAIN_AUTO, SUB_LOITER)),
                                                ("return", 14607, (PX4_MAIN_AUTO, SUB_RTL))])
def test_heartbeat_loss_and_recovery_policy(sim_factory, session_factory, policy, port, mode):
    sim, s = engaged(sim_factory, session_factory, port, recovery_policy=policy)
    sim.set_param("COM_OBL_RC_ACT", 4)  # its own failsafe lands: the recovery must command `mode`
    with Streamer(s, rate=10.0):
        assert s.start_offboard(timeout=5.0), s.events
        sim.set_link(tx=False)          # autopilot -> bridge goes silent
        lost = time.monotonic()
        assert wait_until(lambda: not s.link_up, 5.0)
        # never before the heartbeat timeout; how late depends on the machine's load, so only bounded
        assert 0.5 <= time.monotonic() - lost <= 5.0
        assert wait_until(lambda: any(lv == "error" and "heartbeat lost" in tx for lv, tx in list(s.events)), 3.0)
        refused = s.arm()
        assert refused.result is None and refused.attempts == 0 and "heartbeat" in refused.reason
        # the bridge stopped commanding: the autopilot's own failsafe acts
        assert wait_until(lambda: sim.counters["offboard_failsafes"] == 1, 5.0)
        n = sim.counters["setpoints"]
        time.sleep(0.3)
        assert sim.counters["setpoints"] == n
        sim.set_link(tx=True)
        assert wait_until(lambda: s.link_up, 5.0)
        assert wait_until(lambda: (sim.main_mode, sim.sub_mode) == mode, 5.0), sim.mode_name
        # ... and waits for the operator although the ROS side still streams
        time.sleep(0.5)
        assert sim.counters["setpoints"] == n and sim.mode_name != "OFFBOARD"
        assert s.suspended_reason and not s.want_control
    assert s.stats["link_losses"] == 1 and s.stats["link_recoveries"] == 1


def test_heartbeat_loss_resume_policy(sim_factory, session_factory):
    sim, s = engaged(sim_factory, session_factory, 14608, recovery_policy="resume")
    with Streamer(s, rate=10.0):
        assert s.start_offboard(timeout=5.0), s.events
        sim.set_link(tx=False)
        assert wait_until(lambda: not s.link_up, 5.0)
        assert wait_until(lambda: sim.mode_name == "AUTO.LOITER", 2.0)  # PX4 failsafe meanwhile
        sim.set_link(tx=True)
        assert wait_until(lambda: s.link_up, 5.0)
        # resume: stream again, then re-enter OFFBOARD after the warm-up
        assert wait_until(lambda: sim.mode_name == "OFFBOARD", 4.0), s.events
        assert s.want_control and not s.suspended_reason
        assert wait_until(lambda: sim.state.vy > 0.5, 3.0)


def test_uplink_loss_autopilot_failsafe(sim_factory, session_factory):
    """Bridge -> autopilot lost while streaming: the autopilot's own offboard-loss failsafe
    holds, and the session, still streaming into the void, lets go instead of fighting."""
    sim, s = engaged(sim_factory, session_factory, 14614)
    with Streamer(s, rate=10.0):
        assert s.start_offboard(timeout=5.0), s.events
        sim.set_link(rx=False)
        assert wait_until(lambda: sim.mode_name == "AUTO.LOITER", 5.0)
        assert sim.counters["offboard_failsafes"] == 1 and sim.counters["rx_dropped"] > 0
        assert wait_until(lambda: bool(s.suspended_reason), 5.0) and not s.want_control
        assert s.link_up  # the downlink still works: telemetry keeps coming
        sim.set_link(rx=True)
        time.sleep(1.0)
        assert sim.mode_name == "AUTO.LOITER"


def test_pilot_override_releases_control(sim_factory, session_factory):
    sim, s = engaged(sim_factory, session_factory, 14610)
    pilot = mavutil.mavlink_connection(f"udpout:{HOST}:14610", source_system=255, source_component=190)
    try:
        with Streamer(s, rate=10.0):
            assert s.start_offboard(timeout=5.0), s.events
            pilot.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            pilot.mav.command_long_send(1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, 1, 3, 0, 0, 0, 0, 0)  # POSCTL
            assert wait_until(lambda: bool(s.suspended_reason), 5.0)
            assert "override" in s.suspended_reason and s.stats["overrides"] == 1
            assert wait_until(lambda: not s.streaming, 5.0)
            time.sleep(1.5)  # the session does not fight the pilot
            assert sim.mode_name == "POSCTL"
            # the operator hands control back explicitly
            assert s.start_offboard(timeout=5.0)
            assert sim.mode_name == "OFFBOARD"
    finally:
        pilot.close()
