"""sar_common.odometry_cdr against rclpy's own serializer, and its errors on bytes that are
not a nav_msgs/Odometry (what a raw subscription may be handed)."""
from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from nav_msgs.msg import Odometry
from rclpy.serialization import serialize_message

from sar_common.odometry_cdr import OdometryDecodeError, decode_odometry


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
    rng = np.random.default_rng(frame_len * 31 + child_len)
    msg = _message(rng, frame_len, child_len)
    sample = decode_odometry(serialize_message(msg))
    p, o = msg.pose.pose.position, msg.pose.pose.orientation
    lin, ang = msg.twist.twist.linear, msg.twist.twist.angular
    assert (sample.sec, sample.nanosec) == (msg.header.stamp.sec, msg.header.stamp.nanosec)
    assert sample.stamp == msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
    assert (sample.frame_id, sample.child_frame_id) == (msg.header.frame_id, msg.child_frame_id)
    assert sample.position == (p.x, p.y, p.z) and sample.orientation == (o.x, o.y, o.z, o.w)
    assert sample.linear == (lin.x, lin.y, lin.z) and sample.angular == (ang.x, ang.y, ang.z)


def test_non_finite_values_come_through_for_the_readers_to_judge() -> None:
    msg = Odometry()
    msg.pose.pose.position.x = math.nan
    msg.twist.twist.linear.z = math.inf
    sample = decode_odometry(serialize_message(msg))
    assert math.isnan(sample.position[0]) and sample.linear[2] == math.inf


def test_big_endian_cdr_is_read_too() -> None:
    rng = np.random.default_rng(7)
    msg = _message(rng, 3, 14)
    little = serialize_message(msg)
    # the same message in big-endian CDR: header 00 00, every number swapped
    body = bytearray(little[4:])
    sec, nanosec, frame_len = struct.unpack_from("<iII", body, 0)
    struct.pack_into(">iII", body, 0, sec, nanosec, frame_len)
    child_at = (12 + frame_len + 3) & ~3
    (child_len,) = struct.unpack_from("<I", body, child_at)
    struct.pack_into(">I", body, child_at, child_len)
    doubles_at = (child_at + 4 + child_len + 7) & ~7
    values = struct.unpack_from("<85d", body, doubles_at)
    struct.pack_into(">85d", body, doubles_at, *values)
    assert decode_odometry(b"\x00\x00\x00\x00" + bytes(body)) == decode_odometry(little)


@pytest.mark.parametrize("data, reason", [
    (b"", "not a CDR"),
    (b"\x00\x01\x00\x00" + b"\x00" * 8, "not a CDR"),                 # too short for a header
    (b"\x00\x07\x00\x00" + b"\x00" * 800, "not a CDR"),               # another encapsulation
    (b"\x00\x01\x00\x00" + struct.pack("<iII", 1, 2, 500) + b"\x00" * 20, "header.frame_id"),
    (b"\x00\x01\x00\x00" + struct.pack("<iII", 1, 2, 0) + b"\x00" * 700, "header.frame_id"),  # no NUL
    (b"\x00\x01\x00\x00" + struct.pack("<iII", 1, 2, 4) + b"map!" + b"\x00" * 700, "header.frame_id"),
    (b"\x00\x01\x00\x00" + struct.pack("<iII", 1, 2, 3) + b"\xff\xfe\x00" + b"\x00" * 700, "UTF-8"),
])
def test_bytes_that_are_no_odometry_say_why(data: bytes, reason: str) -> None:
    with pytest.raises(OdometryDecodeError, match=reason):
        decode_odometry(data)


def test_a_truncated_message_is_refused_at_every_length() -> None:
    data = serialize_message(_message(np.random.default_rng(1), 3, 14))
    for length in range(len(data)):
        with pytest.raises(OdometryDecodeError):
            decode_odometry(data[:length])
    assert decode_odometry(data + b"\x00" * 8) == decode_odometry(data)  # trailing bytes are ignored
