"""nav_msgs/Odometry read straight from its serialized (CDR) bytes, for raw subscriptions.

Every lockstep step's odometry reaches four nodes (controller, coverage, planner, viz).
Converting the whole message into rclpy's Python objects cost each of them about as much
CPU as the rest of the delivery (``bench/bench_message_cost.py`` measures both), and the
readers use a few fields: they subscribe with ``raw=True`` and decode those fields here.

The layout is fixed by the message definition and by XCDR1, the encoding ROS 2's rmw
implementations write (and ``rclpy.serialization.serialize_message`` gives):

- a 4-byte encapsulation header: ``00 01`` little-endian CDR, ``00 00`` big-endian;
- then, aligned relative to the end of that header: ``header.stamp`` (int32 sec, uint32
  nanosec), ``header.frame_id`` and ``child_frame_id`` (uint32 length including the
  terminating NUL, then the bytes), then 85 float64 aligned to 8: pose position (3),
  orientation (4), pose covariance (36), twist linear (3), angular (3), twist covariance (36).

Anything else (short, other encapsulation, unterminated strings) raises
:class:`OdometryDecodeError` with the reason. No rclpy here: tests check it against
rclpy's own serializer.
"""
from __future__ import annotations

import struct
from dataclasses import dataclass

from sar_common import frames

_ENCAPSULATION = {b"\x00\x01": "<", b"\x00\x00": ">"}  # CDR_LE, CDR_BE
_DOUBLES = 85            # pose (3 + 4 + 36) and twist (3 + 3 + 36)
_TWIST_OFFSET = 43 * 8   # bytes from the position to the twist's linear part


class OdometryDecodeError(ValueError):
    """Bytes that are not a serialized nav_msgs/Odometry."""


@dataclass(frozen=True, slots=True)
class OdometrySample:
    """The fields of one nav_msgs/Odometry the graph reads (REP-105: pose in ``frame_id``,
    twist in ``child_frame_id``)."""

    sec: int
    nanosec: int
    frame_id: str
    child_frame_id: str
    position: tuple[float, float, float]
    orientation: tuple[float, float, float, float]  # x, y, z, w
    linear: tuple[float, float, float]
    angular: tuple[float, float, float]

    @property
    def stamp(self) -> float:
        """The header stamp [s] (the arithmetic of sar_common.ros.conversions.time_to_seconds)."""
        return self.sec + self.nanosec * 1e-9

    @property
    def yaw(self) -> float:
        """ENU yaw of the orientation."""
        return frames.yaw_from_quaternion(*self.orientation)

    def velocity_enu(self, yaw: float) -> tuple[float, float, float]:
        """The twist (in the heading-only base_link) rotated into ENU by ``yaw``."""
        vx, vy = frames.body_to_map_velocity(self.linear[0], self.linear[1], yaw)
        return vx, vy, self.linear[2]


def _string(data: bytes, offset: int, order: str, what: str) -> tuple[str, int]:
    """(text, offset after it) of a CDR string starting at body ``offset`` (aligned to 4)."""
    offset = (offset + 3) & ~3
    if len(data) < 4 + offset + 4:
        raise OdometryDecodeError(f"{len(data)} bytes end inside {what}'s length")
    (length,) = struct.unpack_from(order + "I", data, 4 + offset)
    start, end = 4 + offset + 4, 4 + offset + 4 + length
    if length == 0 or end > len(data) or data[end - 1] != 0:
        raise OdometryDecodeError(f"{what}: length {length} does not fit {len(data)} bytes with its NUL")
    try:
        text = data[start:end - 1].decode("utf-8")
    except UnicodeDecodeError as exc:
        raise OdometryDecodeError(f"{what} is not UTF-8: {exc}") from None
    return text, offset + 4 + length


def decode_odometry(data: bytes) -> OdometrySample:
    """The :class:`OdometrySample` of a serialized nav_msgs/Odometry."""
    data = bytes(data)
    order = _ENCAPSULATION.get(data[:2])
    if order is None or len(data) < 16:
        raise OdometryDecodeError(f"not a CDR nav_msgs/Odometry: {len(data)} bytes, header {data[:4].hex()}")
    sec, nanosec = struct.unpack_from(order + "iI", data, 4)
    frame_id, offset = _string(data, 8, order, "header.frame_id")
    child_frame_id, offset = _string(data, offset, order, "child_frame_id")
    offset = 4 + ((offset + 7) & ~7)
    if len(data) < offset + 8 * _DOUBLES:
        raise OdometryDecodeError(f"{len(data)} bytes end inside the pose and twist ({offset + 8 * _DOUBLES} needed)")
    pose = struct.unpack_from(order + "7d", data, offset)
    twist = struct.unpack_from(order + "6d", data, offset + _TWIST_OFFSET)
    return OdometrySample(sec, nanosec, frame_id, child_frame_id, pose[:3], pose[3:], twist[:3], twist[3:])
