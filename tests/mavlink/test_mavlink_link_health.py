"""Telemetry health at the protocol layer: stale position (unit), TIMESYNC with the
simulator and answering the autopilot's requests, wrong-key packets counted apart from
unsigned ones, and a GCS beside the bridge through ``gcs_url``."""
import time

import pytest
from mavlink_testlib import FAST, HOST, wait_until
from wait_testlib import scaled
from pymavlink import mavutil

from mavlink_bridge.link_health import StalenessMonitor, TimeSync
from mavlink_bridge.link import mavlink


def test_staleness_monitor():
    m = StalenessMonitor(1.0)
    assert m.update(10.0, None, None) is None and not m.stale          # no link: nothing stale
    assert m.update(10.5, None, 10.0) is None                           # link up 0.5 s, no position yet
    assert m.update(11.2, None, 10.0) == "stale" and m.episodes == 1
    assert m.update(11.3, 11.25, 10.0) == "fresh"
    assert m.update(12.0, 11.25, 10.0) is None
    assert m.update(12.4, 11.25, 10.0) == "stale" and m.age(12.4, 11.25, 10.0) == pytest.approx(1.15)
    assert m.update(12.5, 11.25, None) == "fresh"                       # link lost: reported as such
    with pytest.raises(ValueError):
        StalenessMonitor(0.0)


def test_timesync_estimator():
    ts = TimeSync()
    sent = ts.request(1_000_000_000)
    assert ts.on_timesync(5_000_000_000, sent, 1_004_000_000) is None   # 4 ms round trip
    assert ts.rtt_ms == pytest.approx(4.0) and ts.offset_s == pytest.approx(3.998)
    assert ts.on_timesync(7, 99, 123) is None and ts.replies_received == 1  # not ours: ignored
    assert ts.on_timesync(0, 42, 777) == (777, 42)                        # a request: answered


def test_timesync_with_the_simulator_and_answering_requests(sim_factory, session_factory):
    sim = sim_factory(14656, heartbeat_rate=5.0)
    s = session_factory(f"udpout:{HOST}:14656", timesync_period=0.2, **FAST)
    assert s.wait_for_heartbeat(3.0)
    assert wait_until(lambda: s.timesync.replies_received >= 3, 5.0)
    assert 0.0 <= s.timesync.rtt_ms < 500.0
    # the simulator's clock is its boot time: offset = -(our clock at its boot)
    assert s.timesync.offset_s == pytest.approx(-sim._t0, abs=0.05)
    assert sim.counters["timesync_answered"] >= 3


def test_session_answers_the_autopilots_timesync(session_factory):
    ap = mavutil.mavlink_connection(f"udpin:{HOST}:14657", source_system=1, source_component=1)
    try:
        s = session_factory(f"udpout:{HOST}:14657", request_streams=False, timesync_period=0.0, **FAST)
        assert ap.recv_match(type="HEARTBEAT", blocking=True, timeout=3.0) is not None
        deadline, reply = time.monotonic() + 3.0, None
        while reply is None and time.monotonic() < deadline:
            ap.mav.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0, 0)
            ap.mav.timesync_send(0, 123456789)
            m = ap.recv_match(type="TIMESYNC", blocking=True, timeout=0.3)
            reply = m if m is not None and m.ts1 == 123456789 else None
        assert reply is not None and reply.tc1 > 0
        assert s.timesync.requests_answered >= 1
    finally:
        ap.close()


def test_wrong_key_is_counted_and_logged_apart_from_unsigned(sim_factory, session_factory):
    sim_factory(14658, heartbeat_rate=5.0, signing_key=bytes(range(32)))
    s = session_factory(f"udpout:{HOST}:14658", signing_key=bytes(32), request_streams=False, **FAST)
    assert wait_until(lambda: s.stats["badsig_rejected"] >= 3, 3.0), s.stats
    assert s.stats["unsigned_rejected"] == 0 and s.stats["bad_packets"] == 0
    assert s.signing_counters()["badsig"] >= 3
    # (the warning is logged after the counter moves, from the session's receive thread)
    assert wait_until(lambda: any(lv == "warn" and "wrong signature" in tx for lv, tx in list(s.events)), 3.0)


def test_gcs_beside_the_bridge(sim_factory, session_factory):
    """QGroundControl / MAVProxy on gcs_url sees the autopilot and commands it through the
    bridge, while the bridge's own commands keep working."""
    sim = sim_factory(14661, heartbeat_rate=5.0)
    gcs = mavutil.mavlink_connection(f"udpin:{HOST}:14662", source_system=255, source_component=190)
    try:
        s = session_factory(f"udpout:{HOST}:14661", gcs_url=f"udpout:{HOST}:14662", **FAST)
        assert s.wait_for_heartbeat(3.0)
        hb = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=3.0)
        assert hb is not None and hb.get_srcSystem() == 1 and hb.autopilot == mavlink.MAV_AUTOPILOT_PX4
        assert gcs.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=3.0) is not None
        gcs.mav.command_long_send(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                                  0, 0, 0, 0, 0, 0)
        got = {}
        deadline = time.monotonic() + scaled(3.0)
        while len(got) < 2 and time.monotonic() < deadline:
            m = gcs.recv_match(type=["COMMAND_ACK", "AUTOPILOT_VERSION"], blocking=True, timeout=0.2)
            if m is not None and (m.get_type() == "AUTOPILOT_VERSION" or m.target_system == 255):
                got[m.get_type()] = m
        assert got["COMMAND_ACK"].result == mavlink.MAV_RESULT_ACCEPTED and "AUTOPILOT_VERSION" in got
        # the autopilot's stream keeps flowing to the GCS (a count, so waited for: it grows with time)
        assert wait_until(lambda: s.stats["gcs_to_autopilot"] >= 1 and s.stats["autopilot_to_gcs"] > 10, 5.0), s.stats
        assert s.arm().accepted and sim.armed          # the GCS's ACK did not confuse the session
    finally:
        gcs.close()
