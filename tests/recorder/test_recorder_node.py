"""The recorder as a real process: record a run, stop it with SIGINT / SIGTERM, read it back.

The test process publishes several message types (one latched topic published before the
recorder starts), stops the recorder, then reads the file with rosbags (types from the
file's own schemas) and with the mcap library + mcap_ros2 decoding, and checks every value.
"""
from __future__ import annotations

import signal
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from recorder_helpers import CONFIG, RosSession, assert_same, kill_quietly, read_log, start_recorder, stop_process

pytestmark = pytest.mark.timeout(60)


def _messages(seed: int):
    """Deterministic messages of several types, with awkward values (NaN, big arrays)."""
    from builtin_interfaces.msg import Time
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Odometry
    from sar_interfaces.msg import RasterField, SearchStatus, UavSearchStatus
    from sensor_msgs.msg import Image
    from std_msgs.msg import String

    rng = np.random.default_rng(seed)
    out: dict[str, list] = {"string": [], "pose": [], "odom": [], "image": [], "status": []}
    for k in range(5):
        out["string"].append(String(data=f"event {k}: ünïcode ✓ {rng.integers(1 << 30)}"))
        pose = PoseStamped()
        pose.header.stamp = Time(sec=100 + k, nanosec=123_456_789)
        pose.header.frame_id = "map"
        pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = (float(v) for v in rng.normal(size=3) * 100)
        pose.pose.orientation.w = 1.0
        out["pose"].append(pose)
        odom = Odometry()
        odom.header.stamp = Time(sec=200 + k, nanosec=k)
        odom.header.frame_id = "map"
        odom.child_frame_id = "uav0/base_link"
        odom.pose.pose.position.x = float(rng.normal())
        odom.twist.twist.linear.y = -1e-300
        odom.pose.covariance = [float(v) for v in rng.normal(size=36)]
        odom.twist.covariance = [float(v) for v in rng.normal(size=36)]
        out["odom"].append(odom)
        img = Image()
        img.header.stamp = Time(sec=300 + k)
        img.header.frame_id = "uav0/camera_optical"
        img.height, img.width, img.encoding, img.step = 240, 400, "rgb8", 1200
        img.data = rng.integers(0, 256, size=240 * 1200, dtype=np.uint8).tobytes()  # 288 kB
        out["image"].append(img)
        status = SearchStatus()
        status.header.stamp = Time(sec=400 + k)
        status.eta, status.elapsed, status.images_total = float(rng.random()), 12.5 * k, k
        status.run_id, status.valid = "run-42", bool(k % 2)
        status.uavs = [
            UavSearchStatus(uav_id=f"uav{i}", images=k + i, eta_contribution=float(rng.random()),
                            gsd=float("nan") if i else 1.5, last_image_stamp=Time(sec=k, nanosec=i))
            for i in range(2)
        ]
        out["status"].append(status)
    prior = RasterField()
    prior.header.frame_id = "map"
    prior.field_name, prior.units, prior.revision = "prior", "1/m^2", 7
    prior.resolution, prior.width, prior.height = 5.0, 30, 20
    prior.origin.x, prior.origin.y = -75.0, -50.0
    data = rng.random(600, dtype=np.float32)
    data[[0, 17, 599]] = np.nan
    prior.data = data.tolist()
    prior.anchor.latitude, prior.anchor.longitude, prior.anchor.altitude = 43.5, 16.4, 312.0
    out["prior"] = [prior]
    return out


def _topics():
    from sar_common import names

    return {
        "string": names.MISSION_EVENTS,
        "pose": names.uav_topic("uav0", names.POSE),
        "odom": names.uav_topic("uav0", names.ODOMETRY),
        "image": names.uav_topic("uav0", names.CAMERA_IMAGE),
        "status": names.SEARCH_STATUS,
        "prior": names.PRIOR_DENSITY,
    }


def _read_rosbags(path: Path):
    from rosbags.highlevel import AnyReader

    with AnyReader([path]) as reader:
        decoded: dict[str, list] = {}
        for conn, _t, raw in reader.messages():
            decoded.setdefault(conn.topic, []).append(reader.deserialize(raw, conn.msgtype))
        conns = {c.topic: c for c in reader.connections}
        return decoded, conns, reader.typestore


def _read_mcap(path: Path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory


    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        summary = reader.get_summary()
        decoded: dict[str, list] = {}
        times: dict[str, list[tuple[int, int]]] = {}
        for schema, channel, message, ros_msg in reader.iter_decoded_messages(log_time_order=False):
            decoded.setdefault(channel.topic, []).append(ros_msg)
            times.setdefault(channel.topic, []).append((message.log_time, message.publish_time))
        return header, summary, decoded, times


def test_recorder_sigint_records_every_type_exactly(tmp_path: Path, ros_domain: int) -> None:
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from rosbags.rosbag2.metadata import parse_qos
    from rosbags.interfaces import QosDurability, QosReliability
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Odometry
    from sar_common.ros.qos import LATCHED, RELIABLE
    from sar_interfaces.msg import RasterField, SearchStatus
    from sensor_msgs.msg import Image
    from std_msgs.msg import String

    out, log = tmp_path / "run.mcap", tmp_path / "recorder.log"
    msgs, topics = _messages(seed=1), _topics()
    types = {"string": String, "pose": PoseStamped, "odom": Odometry, "image": Image,
             "status": SearchStatus, "prior": RasterField}
    best_effort = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE)
    session = RosSession(ros_domain)
    proc = None
    try:
        pubs = {key: session.node.create_publisher(types[key], topics[key], RELIABLE)
                for key in ("string", "odom", "image", "status")}
        pubs["pose"] = session.node.create_publisher(PoseStamped, topics["pose"], best_effort)
        # Latched state published before the recorder exists.
        pubs["prior"] = session.node.create_publisher(RasterField, topics["prior"], LATCHED)
        pubs["prior"].publish(msgs["prior"][0])
        proc = start_recorder(out, ros_domain, log)
        session.wait_for_subscribers(list(pubs.values()), timeout=15.0, proc=proc, log_path=log)
        for k in range(5):
            for key in ("string", "pose", "odom", "image", "status"):
                pubs[key].publish(msgs[key][k])
            session.spin_for(0.05)
        session.spin_for(1.0)  # delivery
        rc = stop_process(proc, signal.SIGINT)
        proc = None
    finally:
        kill_quietly(proc)
        session.close()
    text = read_log(log)
    assert rc == 0, text
    for topic in topics.values():
        assert f"recording {topic} [" in text, text
    assert "closed " in text and f"{topics['image']}: 5" in text, text

    # rosbags, types registered from the file's own schemas
    decoded, conns, typestore = _read_rosbags(out)
    for key, topic in topics.items():
        assert topic in decoded, f"{topic} missing; recorded: {sorted(decoded)}"
        assert len(decoded[topic]) == len(msgs[key]), (topic, len(decoded[topic]))
        for sent, got in zip(msgs[key], decoded[topic]):
            assert_same(sent, got, topic)
    assert "/parameter_events" not in decoded  # excluded by default
    assert "/rosout" in conns  # part of the run: recorded
    for key, topic in topics.items():
        conn = conns[topic]
        assert conn.msgtype == types[key].__module__.split(".")[0] + "/msg/" + types[key].__name__
        assert conn.ext.serialization_format == "cdr"
        qos = conn.ext.offered_qos_profiles
        assert len(qos) == 1
        assert qos[0].durability == (QosDurability.TRANSIENT_LOCAL if key == "prior" else QosDurability.VOLATILE)
        assert qos[0].reliability == (QosReliability.BEST_EFFORT if key == "pose" else QosReliability.RELIABLE)

    # mcap library + mcap_ros2: header, schemas, channels, chunks, and the values again
    header, summary, decoded2, times = _read_mcap(out)
    assert header.profile == "ros2"
    assert summary is not None and summary.statistics is not None
    assert summary.chunk_indexes and all(ci.compression == "zstd" for ci in summary.chunk_indexes)
    assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
    by_topic = {c.topic: c for c in summary.channels.values()}
    for key, topic in topics.items():
        channel = by_topic[topic]
        assert channel.message_encoding == "cdr"
        schema = summary.schemas[channel.schema_id]
        assert schema.name == conns[topic].msgtype
        profiles = yaml.safe_load(channel.metadata["offered_qos_profiles"])
        assert isinstance(profiles, list) and len(profiles) == 1
        assert set(profiles[0]) == {"history", "depth", "reliability", "durability", "deadline", "lifespan",
                                    "liveliness", "liveliness_lease_duration", "avoid_ros_namespace_conventions"}
        assert all(isinstance(profiles[0][k], int) for k in ("history", "depth", "reliability", "durability", "liveliness"))
        assert parse_qos(channel.metadata["offered_qos_profiles"])[0] == conns[topic].ext.offered_qos_profiles[0]
        # the schema text describes exactly the publisher's type: same RIHS01 hash
        assert channel.metadata["topic_type_hash"] == typestore.hash_rihs01(schema.name)
        assert summary.statistics.channel_message_counts[channel.id] == len(msgs[key])
        stamps = [t for t, _ in times[topic]]
        assert stamps == sorted(stamps) and all(p == t for t, p in times[topic])
        assert abs(stamps[0] * 1e-9 - time.time()) < 120  # system time (no use_sim_time)
    assert decoded2[topics["string"]][3].data == msgs["string"][3].data
    assert bytes(decoded2[topics["image"]][4].data) == bytes(msgs["image"][4].data)
    raster = np.asarray(decoded2[topics["prior"]][0].data, dtype=np.float32)
    assert np.array_equal(raster, np.asarray(msgs["prior"][0].data, dtype=np.float32), equal_nan=True)
    assert decoded2[topics["status"]][2].uavs[1].uav_id == "uav1"


@pytest.mark.parametrize("clock_params", [{"use_sim_time": "true"}, {"log_time_from": "recorded_clock"}],
                         ids=["node_clock", "recorded_clock"])
def test_recorder_sigterm_filters_and_sim_time(tmp_path: Path, ros_domain: int, clock_params: dict) -> None:
    """SIGTERM closes the file; include/exclude work; stamps are simulated time, from the
    node's clock under use_sim_time or from the /clock the recording takes.

    Messages that arrive before the first /clock are held and stamped with it. A /clock
    message that is no Clock is recorded as it came and leaves the time as it was.
    """
    from builtin_interfaces.msg import Time
    from mcap.reader import make_reader
    from rosgraph_msgs.msg import Clock
    from sar_common.ros.qos import LATCHED, RELIABLE
    from std_msgs.msg import String


    out, log = tmp_path / "sim.mcap", tmp_path / "recorder.log"
    session = RosSession(ros_domain)
    proc = None
    t0 = 1_000_000_000_000  # 1000 s of simulated time
    recorded_clock = "log_time_from" in clock_params
    try:
        node = session.node
        latched = node.create_publisher(String, "/test/state", LATCHED)
        latched.publish(String(data="state before clock"))
        kept = node.create_publisher(String, "/test/kept", RELIABLE)
        dropped = node.create_publisher(String, "/test/excluded/a", RELIABLE)
        other = node.create_publisher(String, "/other/not_included", RELIABLE)
        clock = node.create_publisher(Clock, "/clock", RELIABLE)
        proc = start_recorder(
            out, ros_domain, log, params_file=CONFIG,
            params={**clock_params, "topics_include": "['/test/.*', '/clock']",
                    "topics_exclude": "['/test/excluded/.*']", "flush_period": "0.3"},
        )
        session.wait_for_subscribers([latched, kept, clock], timeout=15.0, proc=proc, log_path=log)
        session.spin_for(0.6)  # the latched sample reaches the recorder before any /clock
        for k in range(10):
            clock.publish(Clock(clock=Time(sec=(t0 + k * 100_000_000) // 1_000_000_000,
                                           nanosec=(t0 + k * 100_000_000) % 1_000_000_000)))
            session.spin_for(0.05)
            if k == 5 and recorded_clock:  # (rclpy's own /clock reader would take it as a time)
                clock.publish(b"\x00\x01\x00\x00no")  # raw bytes too short for a Clock
            kept.publish(String(data=f"kept {k}"))
            dropped.publish(String(data=f"dropped {k}"))
            other.publish(String(data=f"other {k}"))
            session.spin_for(0.05)
        session.spin_for(0.8)
        # excluded / not included topics never get a recording subscription
        assert dropped.get_subscription_count() == 0 and other.get_subscription_count() == 0
        rc = stop_process(proc, signal.SIGTERM)
        proc = None
    finally:
        kill_quietly(proc)
        session.close()
    text = read_log(log)
    assert rc == 0, text

    with open(out, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()  # seeks to the footer: the file was closed cleanly
        assert summary is not None
        topics = {c.topic for c in summary.channels.values()}
        assert topics == {"/test/state", "/test/kept", "/clock"}, (topics, text)
        rows = [(ch.topic, m.log_time, m.data) for _s, ch, m in reader.iter_messages(log_time_order=False)]
    kept_rows = [r for r in rows if r[0] == "/test/kept"]
    assert len(kept_rows) == 10
    state_rows = [r for r in rows if r[0] == "/test/state"]
    assert len(state_rows) == 1
    # the latched sample came before any clock: stamped with the first simulated time
    assert state_rows[0][1] == t0, state_rows[0][1]
    # kept k was published 50 ms after clock k: stamped with a simulated time near it (the
    # recorder may see it a clock late or early under load), never with system time
    sim_end = t0 + 9 * 100_000_000
    stamps = [stamp for _topic, stamp, _data in kept_rows]
    assert stamps == sorted(stamps)
    for k, stamp in enumerate(stamps):
        assert max(t0, t0 + (k - 2) * 100_000_000) <= stamp <= min(sim_end, t0 + (k + 2) * 100_000_000), (k, stamp)
    assert stamps[-1] - stamps[0] >= 5 * 100_000_000
    clock_rows = [r for r in rows if r[0] == "/clock"]
    assert len(clock_rows) == 10 + recorded_clock
    if recorded_clock:  # each clock stamped with its own time, the bad one (recorded too) with the last
        assert clock_rows[6][2].startswith(b"\x00\x01\x00\x00no")  # (the middleware pads it)
        assert [stamp for _t, stamp, _d in clock_rows] == [t0 + k * 100_000_000 for k in (0, 1, 2, 3, 4, 5, 5, 6, 7, 8, 9)]
        assert "no time taken" in text and "from the recorded /clock" in text


def test_recorder_refuses_bad_parameters(tmp_path: Path, ros_domain: int) -> None:
    """A bad regex and an existing output file stop the node at start with a clear message."""
    (tmp_path / "exists.mcap").write_bytes(b"keep me")
    cases = [
        ({"topics_include": "['/ok', '(unclosed']"}, tmp_path / "a.mcap", "invalid regular expression"),
        ({}, tmp_path / "exists.mcap", "already exists"),
        ({"flush_period": "0.0"}, tmp_path / "b.mcap", "flush_period"),
        ({"log_time_from": "recorded_clock", "topics_exclude": "['/clock']"}, tmp_path / "c.mcap", "needs /clock"),
    ]
    for params, out, message in cases:
        log = tmp_path / f"log_{out.stem}_{len(params)}.txt"
        proc = start_recorder(out, ros_domain, log, params=params)
        try:
            rc = proc.wait(timeout=20)
        finally:
            kill_quietly(proc)
        text = read_log(log)
        assert rc != 0 and message in text, (params, rc, text)
    assert (tmp_path / "exists.mcap").read_bytes() == b"keep me"
    assert not (tmp_path / "a.mcap").exists()


def test_recorder_counts_the_messages_it_falls_behind_on(tmp_path: Path, ros_domain: int) -> None:
    """A recorder frozen (SIGSTOP) while a topic runs on loses what overflows its queue,
    and says exactly how many: recorded + reported lost == published."""
    from mcap.reader import make_reader
    from mission_recorder.recorder_node import LOSSES_METADATA_NAME
    from rclpy.duration import Duration
    from rclpy.serialization import deserialize_message
    from sar_common.ros.qos import RELIABLE
    from std_msgs.msg import String

    out, log = tmp_path / "run.mcap", tmp_path / "recorder.log"
    session = RosSession(ros_domain)
    proc = None
    published = 0
    try:
        pub = session.node.create_publisher(String, "/loss/chatter", RELIABLE)
        proc = start_recorder(out, ros_domain, log, params={"qos_depth": "20"})
        session.wait_for_subscribers([pub], timeout=15.0, proc=proc, log_path=log)
        session.spin_for(0.5)
        for _ in range(10):
            pub.publish(String(data=f"message {published}"))
            published += 1
            session.spin_for(0.02)
        session.spin_for(0.5)
        proc.send_signal(signal.SIGSTOP)
        try:
            for _ in range(400):  # far more than the recorder's depth (20) and the writer's (50)
                pub.publish(String(data=f"message {published}"))
                published += 1
            session.spin_for(0.5)
        finally:
            proc.send_signal(signal.SIGCONT)
        # A condition, not a pause: the samples that did not reach the frozen reader are
        # repaired only at the writer's next heartbeat (3 s with Fast DDS's defaults), so a
        # fixed wait that is long enough on one machine stops the recorder before the
        # repair on a slower one; the 396 samples it never got then leave no gap behind
        # the last one it has, and look like no loss at all. Once the recorder has
        # acknowledged every sample (or been told it is gone), its last one is the last
        # published and every loss is a visible gap.
        assert pub.wait_for_all_acked(Duration(seconds=60.0)), "the recorder never caught up"
        session.spin_for(0.2)
        rc = stop_process(proc, signal.SIGINT)
        proc = None
    finally:
        kill_quietly(proc)
        session.close()
    text = read_log(log)
    assert rc == 0, text
    with open(out, "rb") as handle:
        reader = make_reader(handle)
        recorded = [deserialize_message(m.data, String).data for _, c, m in reader.iter_messages()
                    if c.topic == "/loss/chatter"]
        handle.seek(0)
        losses = {r.name: r.metadata for r in make_reader(handle).iter_metadata()}[LOSSES_METADATA_NAME]
    lost = int(losses.get("/loss/chatter", "0"))
    assert 0 < lost < published and int(losses["total"]) == lost, (losses, text)
    assert len(recorded) + lost == published, (len(recorded), lost, published)
    assert recorded[0] == "message 0" and recorded[-1] == f"message {published - 1}"
    assert "lost" in text and "the recorder fell behind" in text, text
