"""The live view's pure parts: per-client queues, value scaling, replay pacing, mission keys;
and the Foxglove server alone (foxglove-sdk) read by Foxglove's own npm client."""
from __future__ import annotations

import socket
import struct
import threading
import time

import numpy as np
import pytest

from sar_live_view.replay import Pacer, ReplayError, recorded_topics
from sar_live_view.stream import ClientQueues
from sar_live_view.viz import closed_ring, detection_probability, occupancy_values, polygon_centroid
from sar_mission.mission_config import MissionConfigError, default_mission_path, parse_mission, process_specs
from wait_testlib import wait_until


def test_a_blocked_sender_never_blocks_offers_and_drops_are_counted_per_client_and_topic():
    release = threading.Event()
    sent: list[tuple[int, str, bytes]] = []

    def send(client, topic, data, stamp):
        release.wait(30)  # a viewer that takes nothing
        sent.append((client, topic, data))

    queues = ClientQueues(send, capacity=5)
    queues.subscribe(1, "/a")
    queues.subscribe(1, "/b")
    queues.subscribe(2, "/b")
    start = time.monotonic()
    for i in range(100):
        queues.offer("/a", b"a%d" % i, i)
        queues.offer("/b", b"b%d" % i, i)
        queues.offer("/c", b"nobody", i)
    assert time.monotonic() - start < 5.0  # never waits for the sender
    stats = queues.stats()
    assert stats[1].offered == 200 and stats[2].offered == 100
    # each queue holds 5; the sender holds one message in hand
    assert stats[1].dropped + stats[1].sent == 200 - 5
    assert stats[2].dropped + stats[2].sent == 100 - 5
    assert sum(stats[1].dropped_by_topic.values()) == stats[1].dropped
    assert set(stats[2].dropped_by_topic) == {"/b"}
    release.set()
    assert wait_until(lambda: queues.queued() == 0, 30.0)
    # the newest messages are kept: the last 5 of client 2 are b95..b99
    assert [d for c, _, d in sent if c == 2][-5:] == [b"b%d" % i for i in range(95, 100)]
    queues.close()


def test_unsubscribe_drops_queued_messages_and_keeps_counts():
    gate = threading.Event()
    queues = ClientQueues(lambda *a: gate.wait(30), capacity=10)
    queues.subscribe(7, "/x")
    assert queues.wanted_topics() == {"/x"}
    for i in range(4):
        queues.offer("/x", b"x", i)
    queues.unsubscribe(7, "/x")
    assert queues.wanted_topics() == set()
    assert queues.queued() == 0
    assert queues.stats()[7].offered == 4 and queues.stats()[7].subscriptions == 1
    gate.set()
    queues.close()
    with pytest.raises(ValueError):
        ClientQueues(lambda *a: None, capacity=0)


def test_round_robin_between_clients():
    order: list[int] = []
    gate = threading.Event()

    def send(client, topic, data, stamp):
        gate.wait(30)
        order.append(client)

    queues = ClientQueues(send, capacity=100)
    queues.subscribe(1, "/t")
    queues.subscribe(2, "/t")
    for i in range(10):
        queues.offer("/t", b"m", i)
    gate.set()
    assert wait_until(lambda: len(order) == 20, 30.0)
    # after the first message (taken before the gate), no client gets two in a row while both wait
    assert all(a != b for a, b in zip(order[1:-1], order[2:-1]))
    queues.close()


def test_occupancy_values():
    values = np.array([[np.nan, 0.0, 0.5], [1.0, 2.0, -1.0]])
    cells = occupancy_values(values, 0.0, 1.0)
    assert cells.dtype == np.int8
    assert cells.tolist() == [[-1, 0, 50], [100, 100, 0]]
    assert occupancy_values(np.array([3.0, np.nan]), 3.0, 3.0).tolist() == [0, -1]  # empty range
    with pytest.raises(ValueError):
        occupancy_values(values, 0.0, np.nan)
    assert detection_probability(np.array([0.0, np.log(2.0)])) == pytest.approx([0.0, 0.5])


def test_polygon_helpers():
    square = np.array([[0, 0], [2, 0], [2, 2], [0, 2]], dtype=float)
    ring = closed_ring(square)
    assert len(ring) == 5 and np.array_equal(ring[0], ring[-1])
    assert len(closed_ring(ring)) == 5
    assert polygon_centroid(square) == pytest.approx((1.0, 1.0))
    assert polygon_centroid(np.array([[0, 0], [1, 0], [2, 0]])) == pytest.approx((1.0, 0.0))  # degenerate


def test_pacer_maps_log_time_to_wall_time_at_the_rate():
    now = [100.0]
    slept: list[float] = []

    def sleep(s):
        slept.append(s)
        now[0] += s

    pacer = Pacer(10.0, clock=lambda: now[0], sleep=sleep)
    assert pacer.deadline(5_000_000_000) == 100.0
    assert pacer.wait(15_000_000_000)  # 10 s of log at 10x: 1 s of wall
    assert now[0] == pytest.approx(101.0)
    assert Pacer(0.0, clock=lambda: now[0]).deadline(7) == now[0]
    with pytest.raises(ValueError):
        Pacer(-1.0)


def test_replay_refuses_what_is_not_a_recording(tmp_path):
    with pytest.raises(ReplayError, match="no such recording"):
        recorded_topics(tmp_path / "missing.mcap")
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap file at all")
    with pytest.raises(ReplayError, match="mcap_recover"):
        recorded_topics(bad)


def test_mission_keys_for_the_live_view():
    import yaml

    data = yaml.safe_load(default_mission_path().read_text())
    config = parse_mission(data)
    assert config.viz and not config.live_view
    assert "viz_node" in [s.name for s in process_specs(config)]
    data["mission"]["live_view"] = {"enabled": True, "port": 0}
    data["mission"]["viz"] = False
    config = parse_mission(data)
    specs = [s.name for s in process_specs(config)]
    assert "live_view" in specs and "viz_node" not in specs and specs[-1] == "sim_uav"
    assert config.live_view_port == 0
    assert parse_mission(config.to_dict()).live_view  # round trip
    for bad in ({"port": 70000}, {"port": "8765"}, {"enabled": "yes"}, {"colour": 1}, 3):
        data["mission"]["live_view"] = bad
        with pytest.raises(MissionConfigError, match="live_view"):
            parse_mission(data)


def _string_cdr(text: str) -> bytes:
    raw = text.encode() + b"\0"
    return b"\x00\x01\x00\x00" + struct.pack("<I", len(raw)) + raw


def test_foxglove_server_alone_is_read_by_foxglove_client():
    from js_client import report, start_client
    from sar_live_view.foxglove_server import LiveServer

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    subscribed = threading.Event()
    server = LiveServer("127.0.0.1", port, queue_capacity=50, backlog=50,
                        on_subscribe=lambda client, topic: subscribed.set())
    try:
        server.advertise("/chatter", "std_msgs/msg/String", "string data\n")
        client = start_client(f"ws://127.0.0.1:{port}", "--topics", "/chatter:5", "--timeout", "60")
        assert subscribed.wait(60), "the client never subscribed"
        for i in range(5):
            server.offer("/chatter", _string_cdr(f"hello {i}"), 1_000_000_000 + i)
        rep = report(client, timeout=90)
    finally:
        server.stop()
    assert rep["advertised"]["/chatter"] == {"encoding": "cdr", "schemaName": "std_msgs/msg/String",
                                             "schemaEncoding": "ros2msg"}
    assert rep["topics"]["/chatter"]["count"] == 5
    assert rep["topics"]["/chatter"]["first"] == {"data": "hello 0"}
    assert rep["topics"]["/chatter"]["last"] == {"data": "hello 4"}
    stats = server.stats()
    assert sum(s.sent for s in stats.values()) == 5 and sum(s.dropped for s in stats.values()) == 0
