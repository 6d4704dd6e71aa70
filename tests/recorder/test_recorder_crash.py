"""Crashes and shutdowns: a SIGKILLed recorder's file is recovered by ``mcap_recover`` with all
but the last ~1.5 s of messages; an rclpy shutdown closes the file cleanly."""
from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from recorder_helpers import RosSession, kill_quietly, read_log, ros_env, start_recorder
from wait_testlib import scaled

pytestmark = pytest.mark.timeout(60)


def test_recorder_sigkill_then_recover_loses_at_most_last_1_5_s(tmp_path: Path, ros_domain: int) -> None:
    from mcap.reader import make_reader
    from rosbags.highlevel import AnyReader
    from sar_common.ros.qos import RELIABLE
    from sensor_msgs.msg import Image
    from std_msgs.msg import String


    broken, fixed, log = tmp_path / "crash.mcap", tmp_path / "fixed.mcap", tmp_path / "recorder.log"
    session = RosSession(ros_domain)
    proc = None
    sent: list[tuple[float, str]] = []
    images: list[bytes] = []
    try:
        steady = session.node.create_publisher(String, "/test/steady", RELIABLE)
        camera = session.node.create_publisher(Image, "/test/image", RELIABLE)
        proc = start_recorder(broken, ros_domain, log)
        session.wait_for_subscribers([steady, camera], timeout=15.0, proc=proc, log_path=log)
        rng = np.random.default_rng(3)
        start = time.monotonic()
        k = 0
        while time.monotonic() - start < 4.0:  # 20 Hz for 4 s of wall time
            text = f"seq {k:04d}"
            steady.publish(String(data=text))
            sent.append((time.monotonic(), text))
            if k % 4 == 0:
                img = Image(height=100, width=1000, encoding="mono8", step=1000)
                img.data = rng.integers(0, 256, 100_000, dtype=np.uint8).tobytes()
                camera.publish(img)
                images.append(bytes(img.data))
            k += 1
            session.spin_for(max(0.0, start + k * 0.05 - time.monotonic()))
        kill_time = time.monotonic()
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
        proc = None
    finally:
        kill_quietly(proc)
        session.close()

    # without a footer, seeking readers refuse the file: recovery is needed
    with pytest.raises(Exception):
        with AnyReader([broken]) as reader:
            list(reader.messages())

    result = subprocess.run(
        [sys.executable, "-m", "mission_recorder.recover", str(broken), "-o", str(fixed)],
        env=ros_env(ros_domain), capture_output=True, text=True, timeout=30,
    )
    assert result.returncode == 0, result.stderr + result.stdout
    assert "/test/steady:" in result.stdout and "time range:" in result.stdout, result.stdout

    with AnyReader([fixed]) as reader:
        got = {"/test/steady": [], "/test/image": []}
        for conn, _t, raw in reader.messages():
            if conn.topic in got:
                msg = reader.deserialize(raw, conn.msgtype)
                got[conn.topic].append(msg.data if conn.topic == "/test/steady" else bytes(msg.data))
    texts = [t for _w, t in sent]
    n = len(got["/test/steady"])
    assert got["/test/steady"] == texts[:n], "recovered messages are not the published prefix"
    # everything sent more than 1.5 s before the kill is there
    must_have = sum(1 for wall, _t in sent if wall < kill_time - 1.5)
    assert n >= must_have, (n, must_have, len(sent), read_log(log))
    assert must_have >= 40  # the test really covered seconds of recording
    m = len(got["/test/image"])
    assert got["/test/image"] == images[:m] and m >= (must_have - 1) // 4

    # the recovered file is complete: summary, statistics, zstd chunk indexes
    with open(fixed, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None
    steady_id = next(c.id for c in summary.channels.values() if c.topic == "/test/steady")
    assert summary.statistics.channel_message_counts[steady_id] == n
    assert summary.chunk_indexes and all(ci.compression == "zstd" for ci in summary.chunk_indexes)
    channel = summary.channels[steady_id]
    assert "offered_qos_profiles" in channel.metadata and channel.message_encoding == "cdr"
    assert f"/test/steady: {n}" in result.stdout


def test_recorder_closes_file_on_rclpy_shutdown(tmp_path: Path, context) -> None:
    """In-process: rclpy.shutdown() of the node's context writes the summary and footer."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from sar_common.ros.qos import RELIABLE
    from std_msgs.msg import String

    from mcap.reader import make_reader
    from mission_recorder.recorder_node import McapRecorderNode

    out = tmp_path / "inproc.mcap"
    try:
        recorder = McapRecorderNode(
            context=context, parameter_overrides=[Parameter("output", value=str(out))]
        )
        peer = rclpy.create_node("peer", context=context)
        pub = peer.create_publisher(String, "/test/inproc", RELIABLE)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(recorder)
        executor.add_node(peer)
        deadline = time.monotonic() + scaled(15.0)
        while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        assert pub.get_subscription_count() > 0
        for k in range(7):
            pub.publish(String(data=str(k)))
        deadline = time.monotonic() + scaled(30.0)
        while recorder._writer.message_counts().get("/test/inproc", 0) < 7 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
    finally:
        rclpy.try_shutdown(context=context)  # runs the recorder's on_shutdown: close()
    with open(out, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        data = [m.data for _s, c, m in reader.iter_messages() if c.topic == "/test/inproc"]
    from rclpy.serialization import deserialize_message

    assert [deserialize_message(d, String).data for d in data] == [str(k) for k in range(7)]
