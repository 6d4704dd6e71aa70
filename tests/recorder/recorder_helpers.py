"""Shared helpers of the recorder tests: running the recorder process, publishing, comparing.

Each test that starts ROS processes takes its own ROS_DOMAIN_ID (the ``ros_domain``
fixture) so that no other test's traffic can leak into the recording.
"""
from __future__ import annotations

import array
import math
import signal
import subprocess
from pathlib import Path
from typing import Any

import numpy as np

import ros_testlib
from ros_testlib import RosSession, read_log, start_recorder  # noqa: F401 - the recorder tests' driver and node, shared

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / "src" / "mission_recorder" / "config" / "mcap_recorder.yaml"


ros_env = ros_testlib.unbuffered_ros_env


def stop_process(proc: subprocess.Popen, sig: int = signal.SIGINT, timeout: float = 10.0) -> int:
    """Send ``sig`` and wait; kill it if it does not exit. Returns the exit code."""
    if proc.poll() is None:
        proc.send_signal(sig)
    try:
        return proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(timeout=5)
        raise AssertionError(f"recorder did not exit within {timeout} s of signal {sig}") from None


def kill_quietly(proc: subprocess.Popen | None) -> None:
    if proc is not None and proc.poll() is None:
        proc.kill()
        proc.wait(timeout=5)


# --- comparing rclpy messages (as published) with decoded ones ---------------------
def _as_array(value: Any) -> np.ndarray | None:
    if isinstance(value, np.ndarray):
        return value
    if isinstance(value, array.array):
        return np.array(value)
    if isinstance(value, (bytes, bytearray)):
        return np.frombuffer(bytes(value), dtype=np.uint8)
    return None


def assert_same(published: Any, decoded: Any, path: str = "msg") -> None:
    """Field-by-field equality of an rclpy message and a decoded one (rosbags / mcap_ros2)."""
    if hasattr(published, "get_fields_and_field_types"):
        for field in published.get_fields_and_field_types():
            assert hasattr(decoded, field), f"{path}.{field} missing in decoded message"
            assert_same(getattr(published, field), getattr(decoded, field), f"{path}.{field}")
        return
    pub_arr, dec_arr = _as_array(published), _as_array(decoded)
    if pub_arr is not None or dec_arr is not None or isinstance(published, (list, tuple)):
        pub_list = list(published) if pub_arr is None else pub_arr
        dec_list = list(decoded) if dec_arr is None else dec_arr
        assert len(pub_list) == len(dec_list), f"{path}: length {len(pub_list)} != {len(dec_list)}"
        if pub_arr is not None and dec_arr is not None and pub_arr.dtype.kind in "fiub":
            floats = pub_arr.dtype.kind == "f"
            assert np.array_equal(pub_arr, dec_arr, equal_nan=floats), f"{path}: arrays differ"
            return
        for i, (a, b) in enumerate(zip(pub_list, dec_list)):
            assert_same(a, b, f"{path}[{i}]")
        return
    if isinstance(published, float) and math.isnan(published):
        assert isinstance(decoded, float) and math.isnan(decoded), f"{path}: NaN became {decoded!r}"
        return
    if isinstance(published, (bytes, bytearray)) and isinstance(decoded, int):
        published = published[0]
    assert published == decoded, f"{path}: {published!r} != {decoded!r}"
