"""ROS messages read from their serialized (CDR) bytes, for raw subscriptions, and the
planner's route written as bytes (:func:`encode_path`).

Every lockstep step's odometry reaches the controller and its setpoint the simulator; the
planner, the coverage node and the viz node read the pose, the planner every m (a raster
of 650 kB). rclpy's conversion of a message into its Python objects cost each reader about
as much CPU as the rest of the delivery (``bench/bench_message_cost.py`` measures both).
Those readers subscribe with ``raw=True`` and decode here with rosbags' typestore of the
Jazzy message definitions, the project's own registered from their installed ``.msg``
files: plain dataclasses with the same field names (``msg.header.stamp.sec``,
``msg.pose.pose.position.x``; numeric arrays as numpy arrays) in about a tenth of the time
(an eighth for m), and a clear error for bytes that are not the type (truncated, another
encapsulation, a string without its terminator). The messages of every step are walked
with ``struct`` instead (odometry, PoseStamped, TwistStamped, Clock: NamedTuples with the
same field names; a route's poses as an array), and the ones the simulator, the
controller and the planner publish are packed here as bytes (``encode_*``): in the
running graph rclpy's objects cost several times a microbenchmark's figure
(docs/ARCHITECTURE.md, "Executors and the cost of a step"). No rclpy here.
"""
from __future__ import annotations

import struct
from functools import lru_cache
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np


class CdrDecodeError(ValueError):
    """Bytes that are not a serialized message of the expected type."""


# The project's own messages read here, each after the ones it contains.
PROJECT_TYPES = ("sar_interfaces/msg/GeoAnchor", "sar_interfaces/msg/RasterField")


@lru_cache(maxsize=1)
def _typestore() -> Any:
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore  # ~0.1 s: the first reader only

    store = get_typestore(Stores.ROS2_JAZZY)
    types: dict[str, Any] = {}
    for type_name in PROJECT_TYPES:
        text = _installed_definition(type_name)
        if text is not None:
            types.update(get_types_from_msg(text, type_name))
    store.register(types)
    return store


def _installed_definition(type_name: str) -> str | None:
    """The ``.msg`` text of an installed message (ament index), None if it is not installed
    (decoding it then fails with a CdrDecodeError that says so)."""
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

    package, _, name = type_name.split("/")
    try:
        return (Path(get_package_share_directory(package)) / "msg" / f"{name}.msg").read_text()
    except (PackageNotFoundError, LookupError, ValueError, OSError):
        return None


def decode(data: bytes, type_name: str) -> Any:
    """The message ``type_name`` (e.g. ``nav_msgs/msg/Odometry``) serialized in ``data``."""
    walker = _WALKERS.get(type_name)
    if walker is not None:
        try:
            return walker(memoryview(data))
        except (struct.error, ValueError, IndexError) as exc:  # UnicodeDecodeError is a ValueError
            raise CdrDecodeError(f"{len(data)} bytes are no {type_name}: {exc}") from None
    store = _typestore()
    if type_name not in store.types:
        raise CdrDecodeError(f"no definition of {type_name} (is its package installed and sourced?)")
    try:
        return store.deserialize_cdr(data, type_name)
    except Exception as exc:  # noqa: BLE001 - rosbags raises SerdeError, struct and index errors alike
        raise CdrDecodeError(f"{len(data)} bytes are no {type_name}: {exc}") from None


ODOMETRY = "nav_msgs/msg/Odometry"
TWIST_STAMPED = "geometry_msgs/msg/TwistStamped"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
CLOCK = "rosgraph_msgs/msg/Clock"
RASTER_FIELD = "sar_interfaces/msg/RasterField"  # its float32[] data: a numpy array (rclpy's copy costs 8x)


class Time(NamedTuple):
    sec: int
    nanosec: int


class Header(NamedTuple):
    stamp: Time
    frame_id: str


class Vector3(NamedTuple):  # also geometry_msgs/Point: the same fields
    x: float
    y: float
    z: float


class Quaternion(NamedTuple):
    x: float
    y: float
    z: float
    w: float


class Pose(NamedTuple):
    position: Vector3
    orientation: Quaternion


class Twist(NamedTuple):
    linear: Vector3
    angular: Vector3


class PoseWithCovariance(NamedTuple):
    pose: Pose
    covariance: np.ndarray  # (36,) float64


class TwistWithCovariance(NamedTuple):
    twist: Twist
    covariance: np.ndarray  # (36,) float64


class PoseStamped(NamedTuple):
    header: Header
    pose: Pose


class TwistStamped(NamedTuple):
    header: Header
    twist: Twist


class Clock(NamedTuple):
    clock: Time


class Odometry(NamedTuple):
    """nav_msgs/Odometry's fields as :func:`decode_odometry` reads them (the message's names)."""

    header: Header
    child_frame_id: str
    pose: PoseWithCovariance
    twist: TwistWithCovariance


def decode_odometry(data: bytes) -> Odometry:
    """A nav_msgs/Odometry from its CDR bytes (:func:`decode`, walked with ``struct``)."""
    return decode(data, ODOMETRY)


def _body_and_order(buf: memoryview) -> tuple[memoryview, str]:
    """The CDR body after the 4-byte encapsulation header, and its byte order for struct."""
    if len(buf) < 4 or buf[0] != 0 or buf[1] not in (0, 1):
        raise ValueError("not a plain CDR encapsulation")
    return buf[4:], "<" if buf[1] == 1 else ">"  # CDR aligns every primitive to its size from the body's start


def _string_end(body: memoryview, offset: int, u32: struct.Struct) -> tuple[int, int]:
    """(start of the characters, end past the terminator) of the CDR string at ``offset``
    (aligned to 4 here); ValueError for a length the bytes cannot hold or a missing terminator."""
    offset += -offset % 4
    (length,) = u32.unpack_from(body, offset)
    end = offset + 4 + length
    if length == 0 or end > len(body) or body[end - 1] != 0:
        raise ValueError(f"bad string at byte {offset} (length {length}, no terminator within the message)")
    return offset + 4, end


_POSE_BYTES, _COVARIANCE_BYTES, _TWIST_BYTES = 7 * 8, 36 * 8, 6 * 8
_ODOMETRY_DOUBLES_BYTES = _POSE_BYTES + _COVARIANCE_BYTES + _TWIST_BYTES + _COVARIANCE_BYTES


@lru_cache(maxsize=2)
def _layout(order: str) -> tuple[struct.Struct, struct.Struct, struct.Struct, struct.Struct, np.dtype]:
    """uint32, Time, Pose (7 doubles), Twist (6 doubles) and float64 in one byte order."""
    return (struct.Struct(order + "I"), struct.Struct(order + "iI"), struct.Struct(order + "7d"),
            struct.Struct(order + "6d"), np.dtype(order + "f8"))


def _walk_header(body: memoryview, u32: struct.Struct, stamp: struct.Struct) -> tuple[Header, int]:
    """std_msgs/Header at the body's start and the offset after it."""
    sec, nanosec = stamp.unpack_from(body, 0)
    start, offset = _string_end(body, 8, u32)
    return Header(Time(sec, nanosec), bytes(body[start:offset - 1]).decode("utf-8")), offset


def _doubles_at(body: memoryview, offset: int, size: int, what: str) -> int:
    """The 8-aligned offset of the ``size`` bytes of doubles that end the message."""
    offset += -offset % 8
    if len(body) - offset != size:
        raise ValueError(f"size mismatch: {len(body) - offset} bytes after the strings, {what} take {size}")
    return offset


def _walk_odometry(buf: memoryview) -> Odometry:
    """Every lockstep step's odometry reaches the controller on its critical path: rosbags'
    decoder took about 30 us hot and 0.24 ms of CPU in the running controller (its code
    cold after the other processes ran), this walk 0.10 ms there."""
    body, order = _body_and_order(buf)
    u32, stamp, pose, twist, f8 = _layout(order)
    header, offset = _walk_header(body, u32, stamp)
    start, offset = _string_end(body, offset, u32)
    child_frame_id = bytes(body[start:offset - 1]).decode("utf-8")
    offset = _doubles_at(body, offset, _ODOMETRY_DOUBLES_BYTES, "the pose and twist with their covariances")
    p = pose.unpack_from(body, offset)
    offset += _POSE_BYTES
    pose_covariance = np.frombuffer(body, f8, 36, offset)  # read-only views of the bytes, as decoded
    offset += _COVARIANCE_BYTES
    t = twist.unpack_from(body, offset)
    twist_covariance = np.frombuffer(body, f8, 36, offset + _TWIST_BYTES)
    return Odometry(
        header, child_frame_id,
        PoseWithCovariance(Pose(Vector3(p[0], p[1], p[2]), Quaternion(p[3], p[4], p[5], p[6])), pose_covariance),
        TwistWithCovariance(Twist(Vector3(t[0], t[1], t[2]), Vector3(t[3], t[4], t[5])), twist_covariance),
    )


def _walk_pose_stamped(buf: memoryview) -> PoseStamped:
    body, order = _body_and_order(buf)
    u32, stamp, pose, _, _ = _layout(order)
    header, offset = _walk_header(body, u32, stamp)
    p = pose.unpack_from(body, _doubles_at(body, offset, _POSE_BYTES, "the pose's 7 doubles"))
    return PoseStamped(header, Pose(Vector3(p[0], p[1], p[2]), Quaternion(p[3], p[4], p[5], p[6])))


def _walk_twist_stamped(buf: memoryview) -> TwistStamped:
    """The simulator takes a setpoint every step: rosbags' decoder cost it 0.18 ms of CPU."""
    body, order = _body_and_order(buf)
    u32, stamp, _, twist, _ = _layout(order)
    header, offset = _walk_header(body, u32, stamp)
    t = twist.unpack_from(body, _doubles_at(body, offset, _TWIST_BYTES, "the twist's 6 doubles"))
    return TwistStamped(header, Twist(Vector3(t[0], t[1], t[2]), Vector3(t[3], t[4], t[5])))


def _walk_clock(buf: memoryview) -> Clock:
    body, order = _body_and_order(buf)
    if len(body) != 8:
        raise ValueError(f"size mismatch: {len(body)} bytes, a Clock takes 8")
    return Clock(Time(*_layout(order)[1].unpack_from(body, 0)))


# The messages of every step walked with struct; the rest goes to rosbags' typestore.
_WALKERS = {ODOMETRY: _walk_odometry, POSE_STAMPED: _walk_pose_stamped, TWIST_STAMPED: _walk_twist_stamped,
            CLOCK: _walk_clock}


def encode_clock(stamp_ns: int) -> bytes:
    """The CDR bytes of a rosgraph_msgs/Clock at ``stamp_ns``, for ``Publisher.publish(bytes)``."""
    return _serialized(_layout("<")[1], stamp_parts(int(stamp_ns)), "Clock")


def encode_odometry(stamp_ns: int, frame_id: str, child_frame_id: str, position: Any, orientation: Any,
                    linear: Any, angular: Any) -> bytes:
    """The CDR bytes (little-endian) of a nav_msgs/Odometry with zero covariances.

    The simulator publishes one every step: rclpy's conversion of its message object cost
    44 us hot (a tenth of that as bytes), several times more in the running simulator."""
    frame, child = frame_id.encode("utf-8") + b"\0", child_frame_id.encode("utf-8") + b"\0"
    return _serialized(_odometry_struct(len(frame), len(child)),
                       (*stamp_parts(int(stamp_ns)), len(frame), frame, len(child), child, *position, *orientation,
                        *linear, *angular), "Odometry")


def encode_twist_stamped(stamp_ns: int, frame_id: str, linear: Any, angular: Any) -> bytes:
    """The CDR bytes (little-endian) of a geometry_msgs/TwistStamped: the controller's setpoint
    of every step (rclpy's conversion of the object cost 29 us hot, several times that there)."""
    frame = frame_id.encode("utf-8") + b"\0"
    after_frame = 12 + len(frame)
    return _serialized(_struct(f"<iII{len(frame)}s{-after_frame % 8}x6d"),
                       (*stamp_parts(int(stamp_ns)), len(frame), frame, *linear, *angular), "TwistStamped")


def _serialized(layout: struct.Struct, values: Any, type_name: str) -> bytes:
    """Little-endian CDR: the encapsulation header and ``values`` packed in ``layout``;
    ValueError for a value the layout cannot hold (a stamp beyond Time's int32 seconds)."""
    try:
        return b"\x00\x01\x00\x00" + layout.pack(*values)
    except struct.error as exc:
        raise ValueError(f"a {type_name} that CDR cannot hold: {exc}") from None


@lru_cache(maxsize=32)
def _struct(layout: str) -> struct.Struct:
    """struct's compiled layout, kept: the encoders of every step ask for the same few."""
    return struct.Struct(layout)


def _odometry_struct(frame_bytes: int, child_bytes: int) -> struct.Struct:
    """An Odometry body for these frame id lengths (with terminators), covariances zero."""
    after_frame = 12 + frame_bytes
    after_child = after_frame + -after_frame % 4 + 4 + child_bytes
    return _struct(f"<iII{frame_bytes}s{-after_frame % 4}xI{child_bytes}s{-after_child % 8}x"
                   f"7d{_COVARIANCE_BYTES}x6d{_COVARIANCE_BYTES}x")


def decode_path_poses(data: bytes) -> tuple[tuple[int, int], np.ndarray]:
    """A nav_msgs/Path's header stamp ``(sec, nanosec)`` and its poses as an ``(N, 7)`` array
    of ``x, y, z, qx, qy, qz, qw`` (map frame as sent; the poses' own headers are checked
    and skipped). The controllers take a route every planning epoch: 121 PoseStamped cost
    rclpy 2.7 ms and rosbags 1.5 ms as objects, this walk about a tenth of that."""
    try:
        return _walk_path(memoryview(data))
    except (struct.error, ValueError, IndexError) as exc:
        raise CdrDecodeError(f"{len(data)} bytes are no nav_msgs/msg/Path: {exc}") from None


def encode_path(stamp_ns: int, frame_id: str, poses: np.ndarray, pose_stamps_ns: Any) -> bytes:
    """The CDR bytes (little-endian) of a nav_msgs/Path: header ``stamp_ns`` and
    ``frame_id``, one PoseStamped per row ``x, y, z, qx, qy, qz, qw`` of ``poses`` (N, 7)
    stamped ``pose_stamps_ns[k]`` in the same frame; for ``Publisher.publish(bytes)``.

    The inverse of :func:`decode_path_poses`. The planner sends a route of 121 poses every
    epoch: rclpy took 4.3 ms to build it as objects and 1.4 ms to convert them at publish;
    this ``struct.pack`` of a cached layout takes 0.39 ms. Padding bytes are zero (rclpy's
    serializer leaves them unset), so compare decoded messages, not bytes."""
    poses = np.asarray(poses, dtype=float)
    if poses.size == 0:
        poses = poses.reshape(0, 7)
    if poses.ndim != 2 or poses.shape[1] != 7:
        raise ValueError(f"poses must be (N, 7) x, y, z, qx, qy, qz, qw; got shape {poses.shape}")
    stamps = [stamp_parts(int(ns)) for ns in pose_stamps_ns]
    if len(stamps) != len(poses):
        raise ValueError(f"{len(stamps)} pose stamps for {len(poses)} poses")
    frame = frame_id.encode("utf-8") + b"\0"
    values: list[Any] = [*stamp_parts(int(stamp_ns)), len(frame), frame, len(poses)]
    for (sec, nanosec), row in zip(stamps, poses.tolist()):
        values += (sec, nanosec, len(frame), frame, *row)
    return _serialized(_path_layout(len(frame), len(poses)), values, "Path")


def header_stamp_ns(data: bytes) -> int:
    """The header stamp, in integer nanoseconds, of any message whose first field is a
    std_msgs/Header (e.g. a DetectionArray: its answer to an image is known by the stamp,
    without decoding the detections)."""
    try:
        body, order = _body_and_order(memoryview(data))
        sec, nanosec = _layout(order)[1].unpack_from(body, 0)
    except (struct.error, ValueError) as exc:
        raise CdrDecodeError(f"{len(data)} bytes start with no std_msgs/Header: {exc}") from None
    return sec * 1_000_000_000 + nanosec


def stamp_parts(nanoseconds: int) -> tuple[int, int]:
    """builtin_interfaces/Time's ``(sec, nanosec)`` of a time in integer nanoseconds."""
    return nanoseconds // 1_000_000_000, nanoseconds % 1_000_000_000


@lru_cache(maxsize=32)
def _path_layout(frame_bytes: int, count: int) -> struct.Struct:
    """The little-endian struct of a Path body with ``count`` poses whose frame ids (the
    header's and every pose's) take ``frame_bytes`` bytes with their terminator; the padding
    follows CDR's alignment of each primitive to its size, counted from the body's start."""
    fields, offset = ["<"], 0

    def put(code: str, size: int, align: int) -> None:
        nonlocal offset
        pad = -offset % align
        if pad:
            fields.append(f"{pad}x")
        fields.append(code)
        offset += pad + size

    def header() -> None:
        put("iI", 8, 4)
        put("I", 4, 4)
        put(f"{frame_bytes}s", frame_bytes, 1)

    header()
    put("I", 4, 4)
    for _ in range(count):
        header()
        put("7d", 56, 8)
    return struct.Struct("".join(fields))


def _walk_path(buf: memoryview) -> tuple[tuple[int, int], np.ndarray]:
    body, order = _body_and_order(buf)
    u32, stamp, pose, _, _ = _layout(order)
    sec, nanosec = stamp.unpack_from(body, 0)
    offset = _string_end(body, 8, u32)[1]
    offset += -offset % 4
    (count,) = u32.unpack_from(body, offset)
    offset += 4
    if count * 69 > len(body) - offset:  # a pose takes at least 8 stamp, 5 string and 56 pose bytes
        raise ValueError(f"{count} poses cannot fit in the {len(body) - offset} bytes left")
    poses = np.empty((count, 7))
    for k in range(count):
        offset += -offset % 4
        offset = _string_end(body, offset + 8, u32)[1]
        offset += -offset % 8
        poses[k] = pose.unpack_from(body, offset)
        offset += 56
    return (sec, nanosec), poses
