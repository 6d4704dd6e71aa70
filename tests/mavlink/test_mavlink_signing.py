"""MAVLink 2 signing: with a shared key everything works; unsigned or wrongly signed packets
are rejected in both directions."""
import hashlib
import os

import pytest
from mavlink_testlib import HOST, wait_until
from wait_testlib import stays_false
from pymavlink import mavutil

from mavlink_bridge.link import load_signing_key, mavlink

FAST = dict(heartbeat_period=0.2, heartbeat_timeout=0.6, command_timeout=0.2, command_retries=1)


@pytest.fixture
def key_file(tmp_path):
    path = tmp_path / "mavlink.key"
    path.write_text(hashlib.sha256(b"uav sar test passphrase").hexdigest() + "\n")
    return path


def test_key_file_formats(tmp_path, key_file):
    key = load_signing_key(key_file)
    assert key == hashlib.sha256(b"uav sar test passphrase").digest()
    raw = tmp_path / "raw.key"
    raw.write_bytes(os.urandom(32))
    assert load_signing_key(raw) == raw.read_bytes()
    bad = tmp_path / "bad.key"
    bad.write_text("too short")
    with pytest.raises(ValueError, match="32 raw bytes or 64 hex"):
        load_signing_key(bad)


def test_signed_link_works(sim_factory, session_factory, key_file):
    key = load_signing_key(key_file)
    sim = sim_factory(14630, heartbeat_rate=5.0, signing_key=key)
    s = session_factory(f"udpout:{HOST}:14630", signing_key=key, **FAST)
    assert s.wait_for_heartbeat(3.0), s.events
    assert s.arm().accepted and sim.armed
    counters = s.signing_counters()
    assert counters["goodsig"] > 0 and counters["badsig"] == 0 and counters["rejected"] == 0
    assert sim.counters["unsigned_rejected"] == 0


def test_signed_autopilot_rejects_unsigned_and_wrongly_signed(sim_factory, session_factory, key_file):
    key = load_signing_key(key_file)
    sim = sim_factory(14631, heartbeat_rate=5.0, signing_key=key)
    # Unsigned: the session hears the (signed) autopilot, but its commands are dropped.
    s = session_factory(f"udpout:{HOST}:14631", request_streams=False, **FAST)
    assert s.wait_for_heartbeat(3.0)
    result = s.arm()
    assert result.result is None and result.attempts == 2 and not sim.armed
    assert sim.counters["unsigned_rejected"] >= 2 and sim.counters["commands"] == 0
    s.close()
    # Wrong key: signed, but no signature verifies, in either direction.
    wrong = session_factory(f"udpout:{HOST}:14631", signing_key=bytes(32), request_streams=False, **FAST)
    assert not wrong.wait_for_heartbeat(1.0)
    assert wrong.signing_counters()["badsig"] > 0 and wrong.stats["heartbeats_rx"] == 0
    sig = sim.links[0].conn.mav.signing
    assert sig.badsig_count >= 2  # the session's own heartbeats
    assert not sim.armed and sim.counters["commands"] == 0


def test_signed_bridge_rejects_unsigned_autopilot(sim_factory, session_factory, key_file):
    sim_factory(14632, heartbeat_rate=5.0)  # unsigned autopilot
    s = session_factory(f"udpout:{HOST}:14632", signing_key=load_signing_key(key_file), **FAST)
    assert not s.wait_for_heartbeat(1.5)  # its heartbeats never count
    assert s.stats["unsigned_rejected"] > 0 and s.stats["heartbeats_rx"] == 0
    assert s.telemetry().latitude is None


def test_forged_packet_with_a_stolen_header_is_rejected(sim_factory, key_file):
    """Flip one payload byte of a correctly signed COMMAND_LONG: the signature no longer
    matches and the arming command is dropped."""
    key = load_signing_key(key_file)
    sim = sim_factory(14633, signing_key=key)
    gcs = mavutil.mavlink_connection(f"udpout:{HOST}:14633", source_system=250, source_component=190)
    try:
        gcs.setup_signing(key, sign_outgoing=True)
        msg = gcs.mav.command_long_encode(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        buf = bytearray(msg.pack(gcs.mav))
        buf[10] ^= 0x01  # inside the payload
        gcs.write(bytes(buf))
        assert stays_false(lambda: sim.armed, 0.5)
        assert sim.counters["commands"] == 0
        gcs.mav.send(gcs.mav.command_long_encode(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
        assert wait_until(lambda: sim.armed, 5.0)  # the genuine one is accepted
    finally:
        gcs.close()
