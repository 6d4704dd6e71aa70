"""Pure parts of the recorder: schema text, QoS and topic selection, RunWriter, recovery."""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml
from ament_index_python.packages import get_package_share_directory

from mission_recorder.mcap_writer import RunWriter
from mission_recorder.recover import RecoveryError, main as recover_main, recover
from mission_recorder.schemas import (
    DELIMITER,
    MessageDefinitionSource,
    SchemaNotFoundError,
    definition_types,
    msg_dependencies,
)
from mission_recorder.selection import (
    DURATION_INFINITE_NS,
    OfferedQos,
    TopicFilter,
    adapt_request,
    is_compatible,
    offered_qos_yaml,
)

RECORDED_TYPES = [
    "std_msgs/msg/String", "geometry_msgs/msg/PoseStamped", "nav_msgs/msg/Odometry", "sensor_msgs/msg/Image",
    "sensor_msgs/msg/CameraInfo", "rcl_interfaces/msg/Log", "rosgraph_msgs/msg/Clock", "tf2_msgs/msg/TFMessage",
    "nav_msgs/msg/Path", "geometry_msgs/msg/TwistStamped", "diagnostic_msgs/msg/DiagnosticStatus",
    "sar_interfaces/msg/RasterField", "sar_interfaces/msg/SearchStatus", "sar_interfaces/msg/SearchArea",
    "sar_interfaces/msg/CameraCapture", "sar_interfaces/msg/DetectionArray", "sar_interfaces/msg/HeadingReference",
]


# --- schemas ------------------------------------------------------------------------
def test_recorder_schema_text_layout_is_rosbag2s() -> None:
    source = MessageDefinitionSource()
    share = Path(get_package_share_directory("std_msgs"))
    assert source.full_text("std_msgs/msg/String") == (share / "msg" / "String.msg").read_text()
    text = source.full_text("geometry_msgs/msg/PoseStamped")
    gshare = Path(get_package_share_directory("geometry_msgs"))
    expected = (gshare / "msg" / "PoseStamped.msg").read_text()
    # depth first, sorted dependencies per file, each type once (rosbag2's order)
    for dep, pkg in [("geometry_msgs/Pose", gshare), ("geometry_msgs/Point", gshare),
                     ("geometry_msgs/Quaternion", gshare), ("std_msgs/Header", share),
                     ("builtin_interfaces/Time", Path(get_package_share_directory("builtin_interfaces")))]:
        expected += "\n" + "=" * 80 + "\n" + f"MSG: {dep}\n" + (pkg / "msg" / (dep.split("/")[1] + ".msg")).read_text()
    assert text == expected
    assert definition_types(text, "geometry_msgs/msg/PoseStamped") == [
        "geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/Pose", "geometry_msgs/msg/Point",
        "geometry_msgs/msg/Quaternion", "std_msgs/msg/Header", "builtin_interfaces/msg/Time",
    ]
    status = source.full_text("sar_interfaces/msg/SearchStatus")
    assert status.count("MSG: builtin_interfaces/Time\n") == 1  # used by Header and UavSearchStatus
    assert "MSG: sar_interfaces/UavSearchStatus\n" in status


@pytest.mark.parametrize("type_name", RECORDED_TYPES)
def test_recorder_schema_hash_matches_rosidl(type_name: str) -> None:
    """rosbags parses our text; its RIHS01 hash equals rosidl's (the .json next to the .msg)."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    package, _, name = type_name.split("/")
    ref = json.loads((Path(get_package_share_directory(package)) / "msg" / f"{name}.json").read_text())
    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg(MessageDefinitionSource().full_text(type_name), type_name))
    assert store.hash_rihs01(type_name) == ref["type_hashes"][0]["hash_string"]


def test_recorder_schema_parsing_edge_cases(tmp_path: Path) -> None:
    text = """# comment line: pkg/NotAType x
uint8 MODE_A=1   # a constant
string<=16 short_name
string<=8[<=4] names
wstring wide
  float64[9] matrix
other_pkg/Thing[] things    # comment
other_pkg/msg/Other other
Local local 0
int32[<=3] bounded
builtin_interfaces/Time stamp
"""
    assert msg_dependencies(text, "my_pkg") == [
        "builtin_interfaces/Time", "my_pkg/Local", "other_pkg/Other", "other_pkg/Thing",
    ]
    # a fake installed tree: nested package-local types, a missing dependency
    for pkg, files in {
        "my_pkg": {"Top": "Local[] items\nother_pkg/Thing thing\n", "Local": "float32 v\n", "Broken": "Missing m\n"},
        "other_pkg": {"Thing": "Local inner\nstring<=5 s\n", "Local": "int8 q\n"},
    }.items():
        (tmp_path / pkg / "msg").mkdir(parents=True)
        for name, body in files.items():
            (tmp_path / pkg / "msg" / f"{name}.msg").write_text(body)
    source = MessageDefinitionSource(share_dirs={"my_pkg": tmp_path / "my_pkg", "other_pkg": tmp_path / "other_pkg"},
                                     share_lookup=lambda p: (_ for _ in ()).throw(SchemaNotFoundError(p)))
    top = source.full_text("my_pkg/Top")
    assert top == ("Local[] items\nother_pkg/Thing thing\n"
                   + "\n" + DELIMITER + "MSG: my_pkg/Local\nfloat32 v\n"
                   + "\n" + DELIMITER + "MSG: other_pkg/Thing\nLocal inner\nstring<=5 s\n"
                   + "\n" + DELIMITER + "MSG: other_pkg/Local\nint8 q\n")
    with pytest.raises(SchemaNotFoundError, match="my_pkg/Missing"):
        source.full_text("my_pkg/msg/Broken")
    with pytest.raises(SchemaNotFoundError, match="not of the form"):
        source.full_text("no_slash")
    with pytest.raises(SchemaNotFoundError, match="not installed"):
        MessageDefinitionSource().full_text("no_such_pkg_xyz/msg/Foo")
    with pytest.raises(SchemaNotFoundError, match="does not exist"):
        MessageDefinitionSource().full_text("std_msgs/msg/NoSuchType")


# --- QoS and topic selection --------------------------------------------------------
def _offer(reliability: int = 1, durability: int = 2) -> OfferedQos:
    return OfferedQos(history=3, depth=0, reliability=reliability, durability=durability)


def test_recorder_qos_adaptation() -> None:
    latched = adapt_request("/t", [_offer(1, 1), _offer(1, 1)], 100)
    assert latched.reliable and latched.transient_local and not latched.warnings
    mixed = adapt_request("/t", [_offer(1, 1), _offer(2, 2)], 10)
    assert not mixed.reliable and not mixed.transient_local and len(mixed.warnings) == 2
    assert all(is_compatible(mixed, o) for o in (_offer(1, 1), _offer(2, 2)))
    assert not is_compatible(latched, _offer(1, 2)) and not is_compatible(latched, _offer(2, 1))
    with pytest.raises(ValueError):
        adapt_request("/t", [_offer()], 0)


def test_recorder_offered_qos_yaml_is_rosbag2s() -> None:
    from rosbags.interfaces import QosDurability, QosHistory, QosReliability, QosTime
    from rosbags.rosbag2.metadata import parse_qos

    offers = [_offer(1, 1), OfferedQos(1, 7, 2, 2, deadline_ns=1_500_000_000, lifespan_ns=0, liveliness=3,
                                       liveliness_lease_duration_ns=2, avoid_ros_namespace_conventions=True)]
    text = offered_qos_yaml(offers)
    assert text.splitlines()[:14] == [
        "- history: 3", "  depth: 0", "  reliability: 1", "  durability: 1",
        "  deadline:", "    sec: 9223372036", "    nsec: 854775807",
        "  lifespan:", "    sec: 9223372036", "    nsec: 854775807",
        "  liveliness: 1",
        "  liveliness_lease_duration:", "    sec: 9223372036", "    nsec: 854775807",
    ]
    assert not text.endswith("\n")
    loaded = yaml.safe_load(text)
    assert loaded[1]["deadline"] == {"sec": 1, "nsec": 500_000_000} and loaded[1]["avoid_ros_namespace_conventions"] is True
    parsed = parse_qos(text)
    assert parsed[0].history == QosHistory.UNKNOWN and parsed[0].durability == QosDurability.TRANSIENT_LOCAL
    assert parsed[1].reliability == QosReliability.BEST_EFFORT and parsed[1].depth == 7
    assert parsed[1].liveliness_lease_duration == QosTime(0, 2)
    assert DURATION_INFINITE_NS == 9223372036 * 10**9 + 854775807
    assert offered_qos_yaml([]) == ""


def test_recorder_topic_filter() -> None:
    default = TopicFilter([".*"], ["/parameter_events"])
    assert default("/rosout") and default("/uav0/odom") and not default("/parameter_events")
    only_uav0 = TopicFilter(["/uav0/.*"], ["/uav0/camera/.*"])
    assert only_uav0("/uav0/odom") and not only_uav0("/uav0/camera/image_raw") and not only_uav0("/uav1/odom")
    assert not TopicFilter(["/uav0"], [])("/uav0/odom")  # full match, like rosbag2's regex
    assert TopicFilter([""], [])("/anything")
    with pytest.raises(ValueError, match="topics_exclude: invalid regular expression"):
        TopicFilter([".*"], ["[unclosed"])


# --- RunWriter ----------------------------------------------------------------------
def _serialize(msg) -> bytes:
    from rclpy.serialization import serialize_message

    return serialize_message(msg)


def _write_run(path: Path, n: int = 60, chunk_size: int = 4096, **kwargs) -> list[tuple[str, int, bytes]]:
    from geometry_msgs.msg import PoseStamped
    from std_msgs.msg import String

    rows = []
    with RunWriter(path, chunk_size=chunk_size, **kwargs) as writer:
        writer.add_channel("/events", "std_msgs/msg/String", offered_qos_yaml([_offer()]))
        writer.add_channel("/pose", "geometry_msgs/msg/PoseStamped", offered_qos_yaml([_offer(2, 2)]), "RIHS01_" + "ab" * 32)
        for k in range(n):
            if k % 3 == 0:
                pose = PoseStamped()
                pose.pose.position.x = float(k)
                rows.append(("/pose", 1_000_000_000 + k * 10_000_000, _serialize(pose)))
            else:
                rows.append(("/events", 1_000_000_000 + k * 10_000_000, _serialize(String(data="x" * 200 + str(k)))))
            writer.write(rows[-1][0], rows[-1][2], rows[-1][1])
    return rows


def _read_all(path: Path):
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        rows = [(c.topic, m.log_time, m.data) for _s, c, m in reader.iter_messages(log_time_order=False)]
        return reader.get_header(), summary, rows, list(reader.iter_metadata())


def test_recorder_run_writer_roundtrip(tmp_path: Path) -> None:
    path = tmp_path / "w.mcap"
    rows = _write_run(path)
    header, summary, got, metadata = _read_all(path)
    assert header.profile == "ros2"
    assert got == rows
    assert len(summary.chunk_indexes) > 3 and {c.compression for c in summary.chunk_indexes} == {"zstd"}
    assert summary.statistics.message_count == len(rows)
    schemas = {s.name: s for s in summary.schemas.values()}
    assert set(schemas) == {"std_msgs/msg/String", "geometry_msgs/msg/PoseStamped"}
    assert schemas["geometry_msgs/msg/PoseStamped"].data.decode() == MessageDefinitionSource().full_text(
        "geometry_msgs/msg/PoseStamped")
    channels = {c.topic: c for c in summary.channels.values()}
    assert channels["/pose"].metadata == {"offered_qos_profiles": offered_qos_yaml([_offer(2, 2)]),
                                          "topic_type_hash": "RIHS01_" + "ab" * 32}
    assert "topic_type_hash" not in channels["/events"].metadata
    assert [(m.name, m.metadata) for m in metadata] == [("rosbag2", {"ROS_DISTRO": "jazzy"})]
    # rosbags opens the bare file and decodes with the file's own schemas
    from rosbags.highlevel import AnyReader

    with AnyReader([path]) as reader:
        decoded = [reader.deserialize(raw, c.msgtype) for c, _t, raw in reader.messages()]
    assert decoded[1].data == "x" * 200 + "1" and decoded[3].pose.position.x == 3.0


@pytest.mark.parametrize("compression", ["lz4", "none"])
def test_recorder_run_writer_other_compressions(tmp_path: Path, compression: str) -> None:
    path = tmp_path / f"{compression}.mcap"
    rows = _write_run(path, n=10, compression=compression)
    _h, summary, got, _m = _read_all(path)
    assert got == rows and {c.compression for c in summary.chunk_indexes} == {"" if compression == "none" else "lz4"}


def test_recorder_run_writer_refuses_misuse(tmp_path: Path) -> None:
    path = tmp_path / "m.mcap"
    path.write_bytes(b"old")
    with pytest.raises(FileExistsError):
        RunWriter(path)
    assert path.read_bytes() == b"old"
    with pytest.raises(IsADirectoryError):
        RunWriter(tmp_path)
    with pytest.raises(ValueError, match="compression"):
        RunWriter(tmp_path / "c.mcap", compression="gzip")
    writer = RunWriter(path, overwrite=True)
    writer.add_channel("/a", "std_msgs/msg/String", "")
    assert writer.add_channel("/a", "std_msgs/msg/String", "") == 1
    with pytest.raises(ValueError, match="already recorded"):
        writer.add_channel("/a", "std_msgs/msg/Int32", "")
    with pytest.raises(SchemaNotFoundError):
        writer.add_channel("/b", "std_msgs/msg/NoSuchType", "")
    with pytest.raises(ValueError, match="absolute"):
        writer.add_channel("relative", "std_msgs/msg/String", "")
    with pytest.raises(KeyError, match="add_channel"):
        writer.write("/b", b"\x00\x01\x00\x00", 1)
    with pytest.raises(ValueError, match="negative"):
        writer.write("/a", b"\x00\x01\x00\x00", -5)
    writer.write("/a", _serialize(__import__("std_msgs.msg", fromlist=["String"]).String(data="ok")), 5)
    writer.close()
    writer.close()  # idempotent
    with pytest.raises(ValueError, match="closed"):
        writer.write("/a", b"", 6)
    _h, summary, got, _m = _read_all(path)
    assert [c.topic for c in summary.channels.values()] == ["/a"] and len(got) == 1


def test_recorder_flush_makes_data_durable(tmp_path: Path) -> None:
    """After flush(), a copy of the still-open file (what a SIGKILL leaves) recovers everything."""
    from std_msgs.msg import String

    path = tmp_path / "open.mcap"
    writer = RunWriter(path, chunk_size=1 << 20)
    writer.add_channel("/e", "std_msgs/msg/String", offered_qos_yaml([_offer()]))
    for k in range(25):
        writer.write("/e", _serialize(String(data=str(k))), 10 + k)
    assert writer.unflushed_messages == 25
    writer.flush()
    assert writer.unflushed_messages == 0
    writer.write("/e", _serialize(String(data="after flush")), 100)  # still in the open chunk
    snapshot = tmp_path / "snapshot.mcap"
    shutil.copyfile(path, snapshot)
    writer.close()
    report = recover(snapshot, tmp_path / "snapshot_fixed.mcap")
    assert not report.complete and report.messages_per_topic["/e"] == 25
    _h, _s, got, metadata = _read_all(tmp_path / "snapshot_fixed.mcap")
    assert [m[1] for m in got] == list(range(10, 35))
    assert metadata[0].name == "rosbag2"


# --- recovery -----------------------------------------------------------------------
def test_recorder_recover_truncated_at_any_point(tmp_path: Path) -> None:
    from mcap.reader import make_reader

    full = tmp_path / "full.mcap"
    rows = _write_run(full, n=90, chunk_size=2048)
    with open(full, "rb") as f:
        summary = make_reader(f).get_summary()
    chunks = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    data = full.read_bytes()
    data_end = chunks[-1].chunk_start_offset + chunks[-1].chunk_length
    cuts = sorted({int(x) for x in np.linspace(chunks[0].chunk_start_offset + 1, len(data) - 1, 23)}
                  | {chunks[2].chunk_start_offset + chunks[2].chunk_length})
    for cut in cuts:
        broken, fixed = tmp_path / f"cut{cut}.mcap", tmp_path / f"cut{cut}_fixed.mcap"
        broken.write_bytes(data[:cut])
        report = recover(broken, fixed)
        complete = [c for c in chunks if c.chunk_start_offset + c.chunk_length <= cut]
        last_time = max((c.message_end_time for c in complete), default=-1)
        expected = [r for r in rows if r[1] <= last_time]
        _h, fixed_summary, got, _m = _read_all(fixed)
        assert got == expected, (cut, len(got), len(expected))
        assert fixed_summary.statistics.message_count == len(expected)
        assert report.message_count == len(expected)
        assert report.complete == (cut >= len(data) - 8)  # only the closing magic missing
        if cut >= data_end:
            assert len(expected) == len(rows)
        if expected:
            assert report.start_time_ns == expected[0][1] and report.end_time_ns == expected[-1][1]


def test_recorder_recover_complete_and_damaged_files(tmp_path: Path, capsys) -> None:
    from mcap.reader import make_reader

    full = tmp_path / "ok.mcap"
    rows = _write_run(full, n=60, chunk_size=2048)
    assert recover_main([str(full)]) == 0
    out = capsys.readouterr().out
    fixed = tmp_path / "ok.recovered.mcap"
    assert "source was complete" in out and "/events: 40" in out and "/pose: 20" in out
    _h, s1, got, m1 = _read_all(fixed)
    _h, s0, _r, m0 = _read_all(full)
    assert got == rows and [(m.name, m.metadata) for m in m1] == [(m.name, m.metadata) for m in m0]
    assert [(c.topic, c.metadata, c.message_encoding) for c in s1.channels.values()] == \
           [(c.topic, c.metadata, c.message_encoding) for c in s0.channels.values()]
    assert [(s.name, s.encoding, s.data) for s in s1.schemas.values()] == \
           [(s.name, s.encoding, s.data) for s in s0.schemas.values()]
    assert recover_main([str(full)]) == 1  # output exists: refused without --force
    assert "already exists" in capsys.readouterr().err
    assert recover_main([str(full), "--force"]) == 0

    # flip a byte inside the third chunk: that chunk is skipped, the rest recovered
    with open(full, "rb") as f:
        chunks = sorted(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    data = bytearray(full.read_bytes())
    bad = chunks[2]
    data[bad.chunk_start_offset + bad.chunk_length - 10] ^= 0xFF
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(data[: chunks[-1].chunk_start_offset + chunks[-1].chunk_length]))
    report = recover(damaged, tmp_path / "damaged_fixed.mcap")
    assert report.bad_chunks == 1 and report.chunks == len(chunks) - 1
    _h, _s, got, _m = _read_all(tmp_path / "damaged_fixed.mcap")
    assert got == [r for r in rows if not bad.message_start_time <= r[1] <= bad.message_end_time]

    not_mcap = tmp_path / "text.mcap"
    not_mcap.write_text("hello, I am not an MCAP file")
    with pytest.raises(RecoveryError, match="not an MCAP"):
        recover(not_mcap, tmp_path / "x.mcap")
    assert recover_main([str(not_mcap), "-o", str(tmp_path / "y.mcap")]) == 1
    assert "not an MCAP" in capsys.readouterr().err and not (tmp_path / "y.mcap").exists()
    with pytest.raises(RecoveryError, match="differ"):
        recover(full, full)
    assert recover_main([str(tmp_path / "missing.mcap")]) == 1
