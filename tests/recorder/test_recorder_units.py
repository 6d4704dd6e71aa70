"""The recorder node's bookkeeping, out of the node: pre-clock buffer, clock watch, the
close report, the metadata and output parameters, QoS records and message types."""
import os
import time

import pytest
from rclpy.qos import DurabilityPolicy, QoSPresetProfiles, QoSProfile, ReliabilityPolicy

from mission_recorder.losses import SequenceGapCounter, close_report
from mission_recorder.node_config import metadata_records, output_path
from mission_recorder.recorder_node import subscription_profile
from mission_recorder.schemas import SchemaNotFoundError, import_message_type
from mission_recorder.selection import (
    DURABILITY_TRANSIENT_LOCAL,
    RELIABILITY_BEST_EFFORT,
    RELIABILITY_RELIABLE,
    OfferedQos,
    adapt_request,
)
from mission_recorder.stamps import CLOCK_BACK_TOLERANCE_NS, ClockWatch, PreClockBuffer


def test_pre_clock_buffer_holds_up_to_its_limit_and_drains_in_order():
    buffer = PreClockBuffer(10)
    assert not buffer and buffer.drain() == []
    assert buffer.hold("/a", b"1234") and buffer.hold("/b", b"567890")
    assert len(buffer) == 2 and buffer.held_bytes == 10
    assert not buffer.hold("/c", b"x")  # one byte over: refused, nothing held
    assert len(buffer) == 2 and buffer.held_bytes == 10
    assert buffer.drain() == [("/a", b"1234"), ("/b", b"567890")]
    assert len(buffer) == 0 and buffer.held_bytes == 0 and buffer.hold("/c", b"x")
    assert not PreClockBuffer(0).hold("/a", b"x")  # a zero limit holds nothing
    with pytest.raises(ValueError):
        PreClockBuffer(-1)


def test_clock_watch_reports_a_step_back_beyond_the_tolerance_only():
    watch = ClockWatch()
    assert watch.advance(5_000_000_000) is None
    assert watch.advance(5_000_000_000 - CLOCK_BACK_TOLERANCE_NS) is None  # jitter within a second
    assert watch.advance(2_500_000_000) == pytest.approx(2.5)
    assert watch.last_ns == 5_000_000_000  # the latest stamp stays the reference
    assert watch.advance(7_000_000_000) is None and watch.last_ns == 7_000_000_000


def test_close_report_lists_topics_and_losses():
    info, error = close_report("/tmp/x.mcap", {"/clock": 10, "/uav0/odom": 5}, {})
    assert info == "closed /tmp/x.mcap: 15 messages on 2 topics\n  /clock: 10\n  /uav0/odom: 5"
    assert error is None
    gaps = SequenceGapCounter()
    for seq in (1, 2, 5):
        gaps.observe("/uav0/odom", seq, True)
    info, error = close_report("/tmp/x.mcap", {"/clock": 10, "/uav0/odom": 3}, gaps.lost())
    assert "  /uav0/odom: 3 (2 lost)" in info.splitlines() and "  /clock: 10" in info.splitlines()
    assert error == "2 messages were lost by the recorder: {'/uav0/odom': 2}"


def test_metadata_parameter():
    assert metadata_records("") == {}
    assert metadata_records('{"run": {"seed": "3"}}') == {"run": {"seed": "3"}}
    with pytest.raises(ValueError, match="parameter 'metadata' is not JSON"):
        metadata_records("{run")
    for bad in ('["run"]', '{"run": {"seed": 3}}', '{"run": "x"}'):
        with pytest.raises(ValueError, match="must be a JSON object"):
            metadata_records(bad)


def test_output_path(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    utc = time.struct_time((2026, 12, 18, 7, 40, 5, 4, 352, 0))
    assert output_path("", utc) == str(tmp_path / "mission_20261218-074005.mcap")
    assert output_path("run.mcap", utc) == str(tmp_path / "run.mcap")
    assert output_path("~/run.mcap", utc) == os.path.expanduser("~/run.mcap")


def test_offered_qos_record_of_rclpy_profiles_and_the_request_back():
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    offer = OfferedQos.from_profile(latched)
    assert isinstance(offer, OfferedQos) and offer == OfferedQos.from_profile(latched)
    assert offer.reliability == RELIABILITY_RELIABLE and offer.durability == DURABILITY_TRANSIENT_LOCAL
    sensor = OfferedQos.from_profile(QoSPresetProfiles.SENSOR_DATA.value)
    assert sensor.reliability == RELIABILITY_BEST_EFFORT and sensor.depth == 5
    # the subscription the recorder makes for them: transient local only when all offer it
    profile = subscription_profile(adapt_request("/t", [offer], 100))
    assert int(profile.durability) == DURABILITY_TRANSIENT_LOCAL and profile.depth == 100
    profile = subscription_profile(adapt_request("/t", [offer, sensor], 100))
    assert int(profile.durability) != DURABILITY_TRANSIENT_LOCAL
    assert int(profile.reliability) == RELIABILITY_BEST_EFFORT


def test_import_message_type():
    from nav_msgs.msg import Odometry

    assert import_message_type("nav_msgs/msg/Odometry") is Odometry
    with pytest.raises(ImportError, match="has no type NoSuchType"):
        import_message_type("nav_msgs/msg/NoSuchType")
    with pytest.raises(ImportError):
        import_message_type("no_such_package/msg/Odometry")
    with pytest.raises(SchemaNotFoundError):
        import_message_type("not a type name")
