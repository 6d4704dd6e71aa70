"""sar_common.cdr (the raw odometry readers' decoder) against rclpy's own serializer, and
its errors on bytes that are not the type (what a raw subscription may be handed)."""
from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from nav_msgs.msg import Odometry
from rclpy.serialization import serialize_message

from sar_common.cdr import CdrDecodeError, decode, decode_odometry


def _message(rng: np.random.Generator, frame_len: int, child_len: int) -> Odometry:
    msg = Odometry()
    msg.header.frame_id = "m" * frame_len
    msg.child_frame_id = "ü" * (child_len // 2) + "c" * (child_len % 2)  # multi-byte UTF-8 too
    msg.header.stamp.sec = int(rng.integers(-2**31, 2**31))
    msg.header.stamp.nanosec = int(rng.integers(0, 1_000_000_000))
    v = rng.uniform(-1e4, 1e4, 13)
    pose, twist = msg.pose.pose, msg.twist.twist
    pose.position.x, pose.position.y, pose.position.z = (float(a) for a in v[:3])
    pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w = (float(a) for a in v[3:7])
    twist.linear.x, twist.linear.y, twist.linear.z = (float(a) for a in v[7:10])
    twist.angular.x, twist.angular.y, twist.angular.z = (float(a) for a in v[10:13])
    msg.pose.covariance = rng.uniform(-1, 1, 36).tolist()
    msg.twist.covariance = rng.uniform(-1, 1, 36).tolist()
    return msg


@pytest.mark.parametrize("frame_len", range(0, 9))
@pytest.mark.parametrize("child_len", [0, 1, 5, 14, 15, 16, 17])
def test_every_field_equals_the_message_for_every_string_alignment(frame_len: int, child_len: int) -> None:
    msg = _message(np.random.default_rng(frame_len * 31 + child_len), frame_len, child_len)
    got = decode_odometry(serialize_message(msg))
    assert (got.header.stamp.sec, got.header.stamp.nanosec) == (msg.header.stamp.sec, msg.header.stamp.nanosec)
    assert (got.header.frame_id, got.child_frame_id) == (msg.header.frame_id, msg.child_frame_id)
    for ours, theirs in ((got.pose.pose.position, msg.pose.pose.position), (got.twist.twist.linear, msg.twist.twist.linear),
                         (got.twist.twist.angular, msg.twist.twist.angular)):
        assert (ours.x, ours.y, ours.z) == (theirs.x, theirs.y, theirs.z)
    o, q = got.pose.pose.orientation, msg.pose.pose.orientation
    assert (o.x, o.y, o.z, o.w) == (q.x, q.y, q.z, q.w)
    assert list(got.pose.covariance) == list(msg.pose.covariance)


def test_non_finite_values_come_through_for_the_readers_to_judge() -> None:
    msg = Odometry()
    msg.pose.pose.position.x = math.nan
    msg.twist.twist.linear.z = math.inf
    got = decode_odometry(serialize_message(msg))
    assert math.isnan(got.pose.pose.position.x) and got.twist.twist.linear.z == math.inf


def _packed_odometry(order: str, frame: str, child: str, values: list[float]) -> bytes:
    """An Odometry's CDR bytes packed by hand in either byte order (rclpy writes only little-endian)."""
    body = bytearray(struct.pack(order + "iI", 7, 250))
    for text in (frame, child):
        body += b"\0" * (-len(body) % 4)
        raw = text.encode() + b"\0"
        body += struct.pack(order + "I", len(raw)) + raw
    body += b"\0" * (-len(body) % 8)
    body += struct.pack(order + "85d", *values)
    return (b"\x00\x00" if order == ">" else b"\x00\x01") + b"\x00\x00" + bytes(body)


def test_a_big_endian_odometry_reads_the_same_as_little_endian() -> None:
    values = np.random.default_rng(5).uniform(-1e3, 1e3, 85).tolist()
    little, big = (decode_odometry(_packed_odometry(o, "map", "uav0/base_link", values)) for o in "<>")
    rclpy_read = _message(np.random.default_rng(0), 3, 14)  # the hand packing agrees with rclpy's
    assert decode_odometry(_packed_odometry("<", rclpy_read.header.frame_id, rclpy_read.child_frame_id, [
        *(getattr(rclpy_read.pose.pose.position, a) for a in "xyz"),
        *(getattr(rclpy_read.pose.pose.orientation, a) for a in "xyzw"), *rclpy_read.pose.covariance,
        *(getattr(rclpy_read.twist.twist.linear, a) for a in "xyz"),
        *(getattr(rclpy_read.twist.twist.angular, a) for a in "xyz"), *rclpy_read.twist.covariance,
    ])).pose.pose == decode_odometry(serialize_message(rclpy_read)).pose.pose
    for got in (little, big):
        assert got.header.stamp == (7, 250) and (got.header.frame_id, got.child_frame_id) == ("map", "uav0/base_link")
        assert tuple(got.pose.pose.position) + tuple(got.pose.pose.orientation) == tuple(values[:7])
        assert got.pose.covariance.tolist() == values[7:43]
        assert tuple(got.twist.twist.linear) + tuple(got.twist.twist.angular) == tuple(values[43:49])
        assert got.twist.covariance.tolist() == values[49:]


@pytest.mark.parametrize("data, reason", [
    (b"", "0 bytes are no nav_msgs/msg/Odometry"),
    (b"\x00\x07\x00\x00" + b"\x00" * 800, "encapsulation"),
    (b"\x00\x01\x00\x00" + struct.pack("<iII", 1, 2, 500) + b"\x00" * 20, "nav_msgs/msg/Odometry"),
    (b"\x00\x01\x00\x00" + struct.pack("<iII", 1, 2, 4) + b"map!" + b"\x00" * 700, "terminator"),
])
def test_bytes_that_are_no_odometry_say_why(data: bytes, reason: str) -> None:
    with pytest.raises(CdrDecodeError, match=reason):
        decode_odometry(data)


def test_a_truncated_or_padded_message_is_refused_at_every_length() -> None:
    data = serialize_message(_message(np.random.default_rng(1), 3, 14))
    for length in range(len(data)):
        with pytest.raises(CdrDecodeError):
            decode_odometry(data[:length])
    with pytest.raises(CdrDecodeError, match="size mismatch"):
        decode_odometry(data + b"\x00" * 8)
    with pytest.raises(CdrDecodeError, match="geometry_msgs/msg/TwistStamped"):
        decode(data, "geometry_msgs/msg/TwistStamped")


@pytest.mark.parametrize("units", ["", "1", "1/m^2", "ünïts"])  # every alignment of what follows the strings
def test_the_projects_raster_field_decodes_to_the_same_values_and_a_numpy_array(units: str) -> None:
    from sar_common.cdr import RASTER_FIELD
    from sar_common.geodesy import GeoAnchor
    from sar_common.grid import GridSpec
    from sar_common.ros.conversions import raster_from_msg, raster_to_msg, seconds_to_time

    grid = GridSpec(-12.5, 40.0, 5.0, 7, 3)
    values = np.random.default_rng(len(units)).random(grid.shape)
    values[1, 2] = np.nan
    msg = raster_to_msg(grid, values, "undetected", units, GeoAnchor(45.2, 14.2, 1180.0), seconds_to_time(12.5), 2**40)
    got = decode(serialize_message(msg), RASTER_FIELD)
    assert isinstance(got.data, np.ndarray) and got.data.dtype == np.float32
    assert (got.field_name, got.units, got.revision, got.header.stamp.sec) == ("undetected", units, 2**40, 12)
    assert (got.anchor.latitude, got.anchor.longitude, got.anchor.altitude) == (45.2, 14.2, 1180.0)
    ours, theirs = raster_from_msg(got), raster_from_msg(msg)
    assert ours[0] == theirs[0] == grid
    np.testing.assert_array_equal(ours[1], theirs[1])


@pytest.mark.parametrize("frame_len", [0, 1, 3, 4, 7])
def test_a_paths_poses_walked_from_its_bytes_are_the_messages(frame_len: int) -> None:
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Path

    from sar_common.cdr import decode_path_poses

    rng = np.random.default_rng(frame_len)
    msg = Path()
    msg.header.frame_id = "f" * frame_len
    msg.header.stamp.sec, msg.header.stamp.nanosec = 12, 500_000_000
    for k in range(5):
        pose = PoseStamped()
        pose.header.frame_id = "p" * ((frame_len + k) % 6)  # every alignment of the pose after it
        pose.header.stamp.sec = k
        v = rng.uniform(-1e4, 1e4, 7)
        pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = (float(a) for a in v[:3])
        o = pose.pose.orientation
        o.x, o.y, o.z, o.w = (float(a) for a in v[3:])
        msg.poses.append(pose)
    stamp, poses = decode_path_poses(serialize_message(msg))
    assert stamp == (12, 500_000_000)
    expected = [[p.pose.position.x, p.pose.position.y, p.pose.position.z, p.pose.orientation.x,
                 p.pose.orientation.y, p.pose.orientation.z, p.pose.orientation.w] for p in msg.poses]
    np.testing.assert_array_equal(poses, np.array(expected))
    assert decode_path_poses(serialize_message(Path()))[1].shape == (0, 7)
    data = serialize_message(msg)
    for cut in (3, 10, len(data) // 2, len(data) - 1):
        with pytest.raises(CdrDecodeError, match="nav_msgs/msg/Path"):
            decode_path_poses(data[:cut])
    with pytest.raises(CdrDecodeError, match="nav_msgs/msg/Path"):  # a count no bytes could hold
        count_at = 4 + 8 + 4 + (frame_len + 1 + 3) // 4 * 4  # encapsulation, stamp, frame_id, padding
        decode_path_poses(data[:count_at] + struct.pack("<I", 10**6) + data[count_at + 4:])


@pytest.mark.parametrize("frame_len", [0, 1, 3, 4, 7])
@pytest.mark.parametrize("count", [0, 1, 4])
def test_an_encoded_path_is_what_rclpy_reads(frame_len: int, count: int) -> None:
    from nav_msgs.msg import Path
    from rclpy.serialization import deserialize_message

    from sar_common.cdr import decode_path_poses, encode_path

    rng = np.random.default_rng(10 * frame_len + count)
    poses = rng.uniform(-1e4, 1e4, (count, 7))
    stamps = [int(s) for s in rng.integers(-2**31 * 10**9, 2**31 * 10**9, count)]
    frame = "ü" * (frame_len // 2) + "f" * (frame_len % 2)  # every alignment, multi-byte UTF-8 too
    data = encode_path(12_500_000_001, frame, poses, stamps)
    msg = deserialize_message(data, Path)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id) == (12, 500_000_001, frame)
    assert len(msg.poses) == count
    for row, stamp, pose in zip(poses, stamps, msg.poses):
        assert (pose.header.stamp.sec, pose.header.stamp.nanosec) == divmod(stamp, 1_000_000_000)
        assert pose.header.frame_id == frame
        p, o = pose.pose.position, pose.pose.orientation
        assert [p.x, p.y, p.z, o.x, o.y, o.z, o.w] == row.tolist()
    assert decode_path_poses(data)[0] == (12, 500_000_001)
    np.testing.assert_array_equal(decode_path_poses(data)[1], poses.reshape(-1, 7))


def test_encode_path_refuses_poses_that_are_not_rows_of_seven() -> None:
    from sar_common.cdr import encode_path

    with pytest.raises(ValueError, match=r"\(N, 7\)"):
        encode_path(0, "map", np.zeros((2, 3)), [0, 0])
    with pytest.raises(ValueError, match="1 pose stamps for 2 poses"):
        encode_path(0, "map", np.zeros((2, 7)), [0])
    with pytest.raises(ValueError, match="CDR cannot hold"):  # seconds beyond int32
        encode_path(2**31 * 10**9, "map", np.zeros((0, 7)), [])


@pytest.mark.parametrize("frame_len", range(0, 9))
def test_stamped_pose_twist_and_clock_walked_from_their_bytes_are_the_messages(frame_len: int) -> None:
    from geometry_msgs.msg import PoseStamped, TwistStamped
    from rosgraph_msgs.msg import Clock

    from sar_common.cdr import CLOCK, POSE_STAMPED, TWIST_STAMPED

    rng = np.random.default_rng(frame_len)
    v = rng.uniform(-1e4, 1e4, 13).tolist()
    frame = "ü" * (frame_len // 2) + "f" * (frame_len % 2)
    pose, twist, clock = PoseStamped(), TwistStamped(), Clock()
    for msg in (pose, twist):
        msg.header.frame_id = frame
        msg.header.stamp.sec, msg.header.stamp.nanosec = -5 + frame_len, 999_999_999
    p, o = pose.pose.position, pose.pose.orientation
    p.x, p.y, p.z, o.x, o.y, o.z, o.w = v[:7]
    lin, ang = twist.twist.linear, twist.twist.angular
    lin.x, lin.y, lin.z, ang.x, ang.y, ang.z = v[7:]
    clock.clock.sec, clock.clock.nanosec = 2**31 - 1, frame_len
    got_pose, got_twist = decode(serialize_message(pose), POSE_STAMPED), decode(serialize_message(twist), TWIST_STAMPED)
    for got in (got_pose, got_twist):
        assert (got.header.stamp.sec, got.header.stamp.nanosec, got.header.frame_id) == (-5 + frame_len, 999_999_999,
                                                                                          frame)
    assert tuple(got_pose.pose.position) + tuple(got_pose.pose.orientation) == tuple(v[:7])
    assert tuple(got_twist.twist.linear) + tuple(got_twist.twist.angular) == tuple(v[7:])
    assert decode(serialize_message(clock), CLOCK).clock == (2**31 - 1, frame_len)
    for data, type_name in ((serialize_message(pose), POSE_STAMPED), (serialize_message(twist), TWIST_STAMPED),
                            (serialize_message(clock), CLOCK)):
        for length in range(len(data)):
            with pytest.raises(CdrDecodeError, match=type_name):
                decode(data[:length], type_name)
        with pytest.raises(CdrDecodeError, match="size mismatch"):
            decode(data + b"\x00" * 8, type_name)


@pytest.mark.parametrize("frame_len, child_len", [(0, 0), (3, 14), (4, 15), (5, 16), (7, 17), (8, 1)])
def test_encoded_odometry_and_clock_are_what_rclpy_reads(frame_len: int, child_len: int) -> None:
    from rclpy.serialization import deserialize_message
    from rosgraph_msgs.msg import Clock

    from sar_common.cdr import encode_clock, encode_odometry

    expected = _message(np.random.default_rng(child_len), frame_len, child_len)
    expected.pose.covariance = [0.0] * 36  # the encoder writes zero covariances
    expected.twist.covariance = [0.0] * 36
    pose, twist = expected.pose.pose, expected.twist.twist
    stamp_ns = expected.header.stamp.sec * 1_000_000_000 + expected.header.stamp.nanosec
    data = encode_odometry(stamp_ns, expected.header.frame_id, expected.child_frame_id,
                           (pose.position.x, pose.position.y, pose.position.z),
                           (pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w),
                           (twist.linear.x, twist.linear.y, twist.linear.z),
                           (twist.angular.x, twist.angular.y, twist.angular.z))
    assert deserialize_message(data, Odometry) == expected
    assert len(data) == len(serialize_message(expected))
    clock = deserialize_message(encode_clock(stamp_ns), Clock)
    assert (clock.clock.sec, clock.clock.nanosec) == (expected.header.stamp.sec, expected.header.stamp.nanosec)
    with pytest.raises(ValueError, match="CDR cannot hold"):
        encode_clock(2**31 * 1_000_000_000)


@pytest.mark.parametrize("frame_len", range(0, 9))
def test_an_encoded_twist_stamped_is_what_rclpy_reads(frame_len: int) -> None:
    from geometry_msgs.msg import TwistStamped
    from rclpy.serialization import deserialize_message

    from sar_common.cdr import TWIST_STAMPED, encode_twist_stamped

    v = np.random.default_rng(frame_len).uniform(-30.0, 30.0, 6).tolist()
    frame = "ü" * (frame_len // 2) + "m" * (frame_len % 2)
    data = encode_twist_stamped(12_000_000_345 + frame_len, frame, v[:3], v[3:])
    msg = deserialize_message(data, TwistStamped)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id) == (12, 345 + frame_len, frame)
    lin, ang = msg.twist.linear, msg.twist.angular
    assert [lin.x, lin.y, lin.z, ang.x, ang.y, ang.z] == v
    assert decode(data, TWIST_STAMPED).twist == ((*v[:3],), (*v[3:],))
    with pytest.raises(ValueError, match="CDR cannot hold"):
        encode_twist_stamped(-2**31 * 1_000_000_000 - 1, frame, v[:3], v[3:])


def test_header_stamp_of_a_detection_array_without_decoding_it() -> None:
    from sar_interfaces.msg import Detection, DetectionArray

    from sar_common.cdr import header_stamp_ns

    msg = DetectionArray(uav_id="uav0", image_sequence=12, detections=[Detection(class_name="person")])
    msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id = 1234, 999_999_999, "uav0/camera"
    assert header_stamp_ns(serialize_message(msg)) == 1234 * 1_000_000_000 + 999_999_999
    big = b"\x00\x00\x00\x00" + struct.pack(">iI", -3, 7) + b"\x00" * 8  # big-endian, negative seconds
    assert header_stamp_ns(big) == -3 * 1_000_000_000 + 7
    for bad in (b"", b"\x00\x01\x00\x00\x01", b"\x00\x07\x00\x00" + b"\x00" * 12):
        with pytest.raises(CdrDecodeError, match="start with no std_msgs/Header"):
            header_stamp_ns(bad)
