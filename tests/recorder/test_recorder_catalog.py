"""The recorder node's topic bookkeeping and parameter handling, out of the node (no rclpy):
the topic catalog, channel plans, the log lines, the selection and the opened file."""
from __future__ import annotations

from types import SimpleNamespace

import pytest
from mcap.reader import make_reader

from mission_recorder.catalog import (
    CHECK, FILTERED, NEW, SKIP, TopicCatalog, plan_channel, recording_text)
from mission_recorder.node_config import RecorderNodeConfig, open_writer, parse_selection, startup_text
from mission_recorder.selection import (
    DURABILITY_TRANSIENT_LOCAL,
    DURABILITY_VOLATILE,
    RELIABILITY_BEST_EFFORT,
    RELIABILITY_RELIABLE,
    OfferedQos,
    TopicFilter,
    adapt_request,
)


def _profile(reliability: int, durability: int, depth: int = 10) -> SimpleNamespace:
    """What rclpy's QoSProfile shows OfferedQos.from_profile, without rclpy."""
    forever = SimpleNamespace(nanoseconds=2**63 - 1)
    return SimpleNamespace(history=1, depth=depth, reliability=reliability, durability=durability,
                           deadline=forever, lifespan=forever, liveliness=1, liveliness_lease_duration=forever,
                           avoid_ros_namespace_conventions=False)


def _publisher(type_name: str, type_hash: str, reliability: int = RELIABILITY_RELIABLE,
               durability: int = DURABILITY_VOLATILE) -> SimpleNamespace:
    return SimpleNamespace(topic_type=type_name, topic_type_hash=type_hash,
                           qos_profile=_profile(reliability, durability))


def test_triage_sorts_topics_and_remembers_filtered_ones():
    topics = TopicCatalog(TopicFilter([".*"], ["/parameter_events"]))
    assert topics.triage("/a") == NEW and "/a" not in topics.ignored  # nothing decided until recorded
    assert topics.is_candidate("/a")
    assert not topics.is_candidate("/parameter_events") and "/parameter_events" not in topics.ignored
    assert topics.triage("/parameter_events") == SKIP and topics.ignored["/parameter_events"] == FILTERED
    request = adapt_request("/a", [OfferedQos(1, 10, RELIABILITY_RELIABLE, DURABILITY_VOLATILE)], 100)
    topics.record("/a", "subscription", request)
    assert topics.triage("/a") == CHECK and not topics.is_candidate("/a")
    assert topics.recording["/a"] == ("subscription", request)
    assert topics.ignore("/b", "cannot load Python type x") == "not recording /b: cannot load Python type x"
    assert topics.triage("/b") == SKIP and not topics.is_candidate("/b")


def test_plan_channel_takes_the_first_publishers_type_and_its_offers():
    good_hash = "RIHS01_" + "ab" * 32
    pubs = [_publisher("std_msgs/msg/String", good_hash),
            _publisher("std_msgs/msg/Int32", "RIHS01_" + "cd" * 32),
            _publisher("std_msgs/msg/String", good_hash, RELIABILITY_BEST_EFFORT, DURABILITY_TRANSIENT_LOCAL)]
    plan = plan_channel("/t", ["std_msgs/msg/String", "std_msgs/msg/Int32"], pubs)
    assert plan.type_name == "std_msgs/msg/String" and plan.type_hash == good_hash
    assert plan.offers == (OfferedQos.from_profile(pubs[0].qos_profile), OfferedQos.from_profile(pubs[2].qos_profile))
    assert plan.offers[1].reliability == RELIABILITY_BEST_EFFORT
    assert plan.warning == ("/t carries several types ['std_msgs/msg/String', 'std_msgs/msg/Int32']; "
                            "recording std_msgs/msg/String only")
    # one type: no warning; a hash rosbag2 does not know is left out
    plan = plan_channel("/t", ["std_msgs/msg/String"], [_publisher("std_msgs/msg/String", "TypeHash(...)")])
    assert plan.warning is None and plan.type_hash is None and len(plan.offers) == 1


def test_recording_text_names_the_request():
    latched = OfferedQos(1, 1, RELIABILITY_RELIABLE, DURABILITY_TRANSIENT_LOCAL)
    sensor = OfferedQos(1, 5, RELIABILITY_BEST_EFFORT, DURABILITY_VOLATILE)
    assert recording_text("/map", "nav_msgs/msg/OccupancyGrid", adapt_request("/map", [latched], 10), 1) == \
        "recording /map [nav_msgs/msg/OccupancyGrid] (reliable, transient local, 1 publisher(s))"
    assert recording_text("/s", "T", adapt_request("/s", [latched, sensor], 10), 2) == \
        "recording /s [T] (best effort, volatile, 2 publisher(s))"


def test_incompatible_publishers_are_reported_once_each():
    topics = TopicCatalog(TopicFilter())
    reliable = _profile(RELIABILITY_RELIABLE, DURABILITY_VOLATILE)
    best_effort = _profile(RELIABILITY_BEST_EFFORT, DURABILITY_VOLATILE)
    topics.record("/t", None, adapt_request("/t", [OfferedQos.from_profile(reliable)], 10))
    pubs = [("01", "/ns/ok", reliable), ("02", "/ns/late", best_effort)]
    assert topics.incompatible("/t", pubs) == [
        "/t: publisher /ns/late offers QoS incompatible with the recording subscription "
        "(subscribed when the topic first appeared); its messages are not recorded"]
    assert topics.incompatible("/t", pubs) == []  # already reported
    assert len(topics.incompatible("/t", pubs + [("03", "/other", best_effort)])) == 1  # a new endpoint
    # a best-effort subscription hears every publisher
    topics.record("/u", None, adapt_request("/u", [OfferedQos.from_profile(best_effort)], 10))
    assert topics.incompatible("/u", pubs) == []


def test_parse_selection_names_the_bad_parameter():
    records, topic_filter = parse_selection(RecorderNodeConfig(
        metadata='{"run": {"seed": "3"}}', topics_include=("/uav0/.*",), topics_exclude=None))
    assert records == {"run": {"seed": "3"}}
    assert topic_filter("/uav0/odom") and not topic_filter("/uav1/odom")
    # parameters set to an empty list arrive as None: include all, exclude none
    _, everything = parse_selection(RecorderNodeConfig(topics_include=None, topics_exclude=None))
    assert everything("/parameter_events") and everything("/x")
    with pytest.raises(ValueError, match="topics_exclude"):
        parse_selection(RecorderNodeConfig(topics_exclude=("(",)))
    with pytest.raises(ValueError, match="parameter 'metadata'"):
        parse_selection(RecorderNodeConfig(metadata="{"))


def test_open_writer_writes_the_metadata_records_first(tmp_path, monkeypatch):
    monkeypatch.setenv("ROS_DISTRO", "rolling")
    config = RecorderNodeConfig(compression="lz4", chunk_size=4096)
    path = tmp_path / "run.mcap"
    writer = open_writer(str(path), config, {"run": {"seed": "3"}, "operator": {"name": "x"}})
    writer.close()
    with open(path, "rb") as f:
        metadata = [(m.name, m.metadata) for m in make_reader(f).iter_metadata()]
    assert metadata == [("rosbag2", {"ROS_DISTRO": "rolling"}), ("run", {"seed": "3"}), ("operator", {"name": "x"})]
    with pytest.raises(FileExistsError):  # overwrite is off by default
        open_writer(str(path), config, {})
    open_writer(str(path), RecorderNodeConfig(overwrite=True), {}).close()


def test_startup_text():
    config = RecorderNodeConfig(flush_period=0.5, compression="zstd", chunk_size=65536)
    assert startup_text("/tmp/r.mcap", config, True) == \
        "recording to /tmp/r.mcap (flush every 0.5 s, zstd chunks of 65536 B, simulated time)"
    assert startup_text("/tmp/r.mcap", RecorderNodeConfig(), False).endswith(
        "(flush every 1 s, zstd chunks of 1048576 B, system time)")
