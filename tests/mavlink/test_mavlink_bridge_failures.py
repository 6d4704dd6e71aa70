"""The bridge node (its own process, over DDS) against a scripted PX4-like peer
(scripted_px4.py, not the project's simulator) that fails the way autopilots do:

- HOME_POSITION late (REQUEST_MESSAGE answered FAILED until then): the bridge must not
  arm before it, and says why;
- OFFBOARD denied: bounded requests with back-off, then status ERROR with the autopilot's
  answer, and no arming again on its own;
- position stopped while heartbeats continue: status stale;
- packets signed with a wrong key: counted (badsig) and logged apart from unsigned ones;
- heartbeat lost, streaming stopped: every warning and error reaches the log (rclpy once
  raised on the second severity of one call site and the session swallowed it).
"""
from __future__ import annotations

import hashlib
import sys
import time

import pytest
from bridge_testlib import HOME, PARAMS, TAKEOFF, UAV, Harness, scene
from diagnostic_msgs.msg import DiagnosticStatus
from scripted_px4 import ScriptedPX4

from mavlink_bridge.link import mavlink

FAST = ["-p", "heartbeat_period:=0.2", "-p", "status_period:=0.2", "-p", "command_timeout:=0.3",
        "-p", "home_request_period:=0.5", "-p", "autopilot_fence:=false"]


def bridge(h: Harness, *extra: str):
    h.spawn("bridge", [sys.executable, "-m", "mavlink_bridge.bridge_node", "--ros-args", "--params-file", str(PARAMS),
                       "-p", f"uav_id:={UAV}", "-p", f"connection_url:=udpout:127.0.0.1:{h.port}",
                       "-p", f"takeoff_height:={TAKEOFF}", *FAST, *extra])
    h.spin_until(lambda: h.setpoint_pub.get_subscription_count() > 0, 30.0, "the bridge's setpoint subscription")
    h.spin_until(lambda: h.last_status().get("link") == "up", 15.0, "link up")


def log_has(h: Harness, severity: str, text: str) -> bool:
    return any(f"[{severity}]" in line and text in line for line in h.log_text().splitlines())


@pytest.fixture
def harness(tmp_path, ros_domain):
    made = []

    def make(port: int) -> Harness:
        made.append(Harness(ros_domain, port, tmp_path))
        return made[-1]

    yield make
    for h in made:
        h.close()


def test_late_home_then_offboard_denied(harness):
    h = harness(14650)
    peer = ScriptedPX4(h.port, (HOME.latitude, HOME.longitude, HOME.altitude), release_home=False,
                       deny_offboard=True)
    try:
        bridge(h, "-p", "offboard_attempts:=4", "-p", "offboard_backoff:=0.2", "-p", "offboard_backoff_max:=0.8",
               "-p", "engage_timeout:=30.0")
        scene(h)
        # Setpoints flow, everything else is ready, but home is unknown: no arming.
        h.fly_until(lambda: "home position unknown" in h.last_status().get("prearm", ""), 20.0, "pre-arm refusal")
        h.fly_until(lambda: log_has(h, "WARN", "HOME_POSITION request"), 10.0, "the failed home request logged")
        # the status and the log line come from different threads: wait for the line too
        h.fly_until(lambda: log_has(h, "WARN", "not arming, pre-arm checks fail: home position unknown"), 10.0,
                    "the pre-arm refusal logged")
        s = h.last_status()
        assert s["armed"] == "false" and s["home_known"] == "false" and h.status[-1].level == DiagnosticStatus.WARN
        assert int(s["home_request_failures"]) >= 1 and int(s["prearm_refusals"]) >= 1
        assert not peer.requests(mavlink.MAV_CMD_COMPONENT_ARM_DISARM)
        assert all(r == mavlink.MAV_RESULT_FAILED for _, r in peer.requests(mavlink.MAV_CMD_REQUEST_MESSAGE))

        peer.release_home()
        released = time.monotonic()
        h.fly_until(lambda: bool(peer.requests(mavlink.MAV_CMD_COMPONENT_ARM_DISARM)), 20.0, "arming")
        armed_at = peer.requests(mavlink.MAV_CMD_COMPONENT_ARM_DISARM)[0][0]
        assert armed_at > released
        # the takeoff command follows the arming one: wait for it too, do not read it at once
        takeoffs = lambda: [p for _, c, p, _ in peer.commands if c == mavlink.MAV_CMD_NAV_TAKEOFF]  # noqa: E731
        h.fly_until(lambda: bool(takeoffs()), 20.0, "the takeoff command")
        (takeoff,) = takeoffs()
        assert takeoff[6] == pytest.approx(HOME.altitude + TAKEOFF, abs=0.01)   # from HOME_POSITION

        # OFFBOARD denied: 4 requests with growing waits, then ERROR and hands off.
        h.fly_until(lambda: h.last_status().get("control_error", ""), 30.0, "giving up on offboard")
        s = h.last_status()
        assert "refused offboard 4 time(s)" in s["control_error"] and "DENIED" in s["control_error"]
        assert h.status[-1].level == DiagnosticStatus.ERROR and s["in_control"] == "false"
        asked = [t for t, _ in peer.requests(mavlink.MAV_CMD_DO_SET_MODE, main_mode=6)]
        assert len(asked) == 4, asked
        gaps = [b - a for a, b in zip(asked, asked[1:])]
        for gap, backoff in zip(gaps, (0.2, 0.4, 0.8)):
            assert gap >= backoff, gaps
        assert log_has(h, "WARN", "entering offboard refused (1 of at most 4)"), h.log_text()
        # control_error is in the status before the bridge has logged why: wait for the line
        h.fly_until(lambda: log_has(h, "ERROR", "gave up entering offboard"), 10.0, "the give-up logged")

        # It lands and disarms (the pilot): the bridge never arms again by itself.
        peer.disarm()
        arms = len(peer.requests(mavlink.MAV_CMD_COMPONENT_ARM_DISARM))
        h.fly((0.0, 0.0, 0.0), 7.0)   # longer than the bridge's 5 s between launch attempts
        assert len(peer.requests(mavlink.MAV_CMD_COMPONENT_ARM_DISARM)) == arms
        assert len(peer.requests(mavlink.MAV_CMD_DO_SET_MODE, main_mode=6)) == 4
        assert h.last_status()["control_error"]
    finally:
        peer.close()


def test_stale_position_badsig_and_every_warning_logged(harness, tmp_path):
    h = harness(14651)
    key_file = tmp_path / "key"
    key_file.write_text(hashlib.sha256(b"issue 11").hexdigest())
    peer = ScriptedPX4(h.port, (HOME.latitude, HOME.longitude, HOME.altitude), armed_in_air=20.0,
                       signing_key=hashlib.sha256(b"issue 11").digest())
    try:
        bridge(h, "-p", f"signing_key_file:={key_file}", "-p", "position_timeout:=0.6", "-p", "heartbeat_timeout:=1.0")
        scene(h)
        h.fly_until(lambda: h.last_status().get("in_control") == "true", 20.0, "in control")
        assert h.status[-1].level == DiagnosticStatus.OK

        # Position stops, heartbeats go on: status stale (ERROR while flying), logged.
        peer.position_on = False
        h.fly_until(lambda: h.last_status().get("position_stale") == "true", 10.0, "stale position")
        assert h.status[-1].level == DiagnosticStatus.ERROR and "stale" in h.status[-1].message
        assert h.last_status()["link"] == "up"
        # the status topic can overtake the node's log line in its log file: wait for it, bounded
        h.fly_until(lambda: log_has(h, "WARN", "position telemetry stale"), 10.0, "the stale position logged")
        peer.position_on = True
        h.fly_until(lambda: h.last_status().get("position_stale") == "false", 10.0, "position back")
        h.fly_until(lambda: h.status[-1].level == DiagnosticStatus.OK, 5.0, "status OK again")

        # Wrong key: counted as bad signatures (not as unsigned) and logged.
        peer.send_wrong_key(5)
        h.fly_until(lambda: int(h.last_status().get("badsig_rejected", 0)) >= 5, 10.0, "badsig count")
        s = h.last_status()
        assert int(s["badsig"]) >= 5 and s["unsigned_rejected"] == "0" and int(s["goodsig"]) > 0
        # the status topic can overtake the node's log line in its log file: wait for it, bounded
        h.fly_until(lambda: log_has(h, "WARN", "wrong signature"), 10.0, "the bad signatures logged")

        # The controller goes silent: streaming stopped (WARN).
        h.spin_until(lambda: h.last_status().get("streaming") == "false", 10.0, "stream stop")
        # bounded like the other log lines above (5 s was too short in a busy fresh-clone CI run)
        h.spin_until(lambda: log_has(h, "WARN", "streaming stopped"), 10.0, "stream stop logged")

        # Heartbeats stop: ERROR in the log and in the status published right after it.
        peer.heartbeat_on = False
        h.spin_until(lambda: log_has(h, "ERROR", "autopilot heartbeat lost"), 10.0, "heartbeat loss logged")
        h.spin_until(lambda: h.last_status().get("link") == "down", 5.0, "status link down")
        assert h.status[-1].level == DiagnosticStatus.ERROR
        assert "Logger severity" not in h.log_text()
    finally:
        peer.close()
