"""The vehicle simulator's camera trigger (PX4 TRIG_MODE 2) over a real UDP link, and the
attitude -> yaw conversion the bridge uses to turn CAMERA_IMAGE_CAPTURED into a CameraCapture."""
from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest
from mavlink_testlib import FAST, HOST, wait_until

from mavlink_bridge import frames
from sim_uav.px4_sim import _ned_frd_quaternion
from sar_common.geodesy import PAPER_HOME

PORT = 14690  # below the mission harness's 14700-14999


def test_yaw_of_the_capture_attitude_round_trips():
    for yaw_enu in (0.0, 0.7, 2.5, -1.9, math.pi - 1e-3):
        for roll, pitch in ((0.0, 0.0), (0.15, -0.1), (-0.2, 0.25)):
            q = _ned_frd_quaternion(roll, pitch, frames.yaw_enu_to_ned(yaw_enu))
            assert math.isclose(sum(c * c for c in q), 1.0, rel_tol=1e-12)
            got = frames.yaw_from_mavlink_quaternion(q)
            assert abs(math.remainder(got - yaw_enu, 2 * math.pi)) < 1e-9
    with pytest.raises(ValueError, match="invalid attitude quaternion"):
        frames.yaw_from_mavlink_quaternion([0.0, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError):
        frames.yaw_from_mavlink_quaternion([float("nan"), 0.0, 0.0, 1.0])


def test_time_based_trigger_reports_each_image_with_pose(sim_factory, session_factory):
    sim = sim_factory(PORT, start_height=30.0, params={"TRIG_MODE": 2, "TRIG_INTERVAL": 500.0})
    session = session_factory(f"udpout:{HOST}:{PORT}", **FAST)
    images, triggers = [], []
    lock = threading.Lock()

    def on_message(msg) -> None:
        with lock:
            if msg.get_type() == "CAMERA_IMAGE_CAPTURED":
                images.append((msg, sim.state))
            elif msg.get_type() == "CAMERA_TRIGGER":
                triggers.append(msg)

    session.add_message_callback(on_message)
    assert wait_until(lambda: len(images) >= 5, 10.0), f"{len(images)} images"
    with lock:
        got, trig = list(images), list(triggers)
    index = [m.image_index for m, _ in got]
    assert index == list(range(index[0], index[0] + len(index)))       # consecutive, none lost on loopback
    seqs = [t.seq for t in trig]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))           # triggers consecutive too
    # Each image's CAMERA_TRIGGER carries its number. The first image's trigger may have
    # come before the callback was added (a trigger precedes its image): match by number.
    assert set(index[1:]) <= set(seqs) and seqs[0] <= index[1]
    utc = np.array([m.time_utc for m, _ in got]) * 1e-6
    assert np.diff(utc) == pytest.approx(0.5, abs=0.03)               # TRIG_INTERVAL
    assert abs(utc[-1] - time.time()) < 2.0                            # UTC of the exposure
    geo = frames.GeoFrame(PAPER_HOME)
    for msg, state in got:
        assert msg.capture_result == 1
        position = geo.global_int_to_enu(msg.lat, msg.lon, msg.alt)
        assert position == pytest.approx([state.x, state.y, state.z], abs=0.05)  # hovering at its start point
        assert msg.relative_alt == pytest.approx(30000, abs=50)
        assert abs(math.remainder(frames.yaw_from_mavlink_quaternion(msg.q) - state.yaw, 2 * math.pi)) < 1e-3


def test_no_trigger_unless_configured(sim_factory, session_factory):
    sim_factory(PORT + 1, start_height=30.0)
    session = session_factory(f"udpout:{HOST}:{PORT + 1}", **FAST)
    seen = []
    session.add_message_callback(lambda m: seen.append(m.get_type()))
    assert wait_until(lambda: "GLOBAL_POSITION_INT" in seen, 5.0)
    time.sleep(1.5)
    assert "CAMERA_IMAGE_CAPTURED" not in seen and "CAMERA_TRIGGER" not in seen
