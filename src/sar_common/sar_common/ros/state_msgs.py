"""A UAV's state and camera as messages, and back, written once for every node.

sim_uav and the MAVLink bridge publish the same ``odom`` / ``pose`` / ``/tf`` triple and
the same ``camera/capture``; the planners, the controllers, the coverage node and the viz node read the odometry back
(raw, decoded by :mod:`sar_common.cdr`).
Frames (REP-103/105): the pose in ``map`` (ENU), the twist in the child frame
``<uav>/base_link`` (x forward, y left, z up). The frame maths is :mod:`sar_common.frames`
(pure, shared with the readers of recordings that have no rclpy).
"""
from __future__ import annotations

import array
from typing import Any, Sequence

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Pose, PoseArray, PoseStamped, TransformStamped
from nav_msgs.msg import Odometry
from sar_interfaces.msg import CameraCapture
from sensor_msgs.msg import CameraInfo, Image

from sar_common import frames, names
from sar_common.presets import CameraSpec

Vector3 = Sequence[float]

NS = 1_000_000_000


def ns_to_time(ns: int) -> Time:
    """builtin_interfaces/Time of integer nanoseconds (exact, no float rounding)."""
    return Time(sec=ns // NS, nanosec=ns % NS)


def time_msg(stamp: Any) -> Time:
    """builtin_interfaces/Time with the sec and nanosec of ``stamp``, e.g. of a message a
    raw subscription decoded with sar_common.cdr (a tuple or rosbags dataclass, not publishable)."""
    return Time(sec=stamp.sec, nanosec=stamp.nanosec)


def time_to_ns(stamp: Any) -> int:
    """Integer nanoseconds of a builtin_interfaces/Time (exact)."""
    return stamp.sec * NS + stamp.nanosec


class StateMessages:
    """One UAV's reused ``odom``, ``pose`` and ``/tf`` messages: ``map -> base_link``."""

    def __init__(self, base_link: str) -> None:
        self.odometry, self.pose, self.transform = Odometry(), PoseStamped(), TransformStamped()
        self.odometry.header.frame_id = self.pose.header.frame_id = self.transform.header.frame_id = names.MAP_FRAME
        self.odometry.child_frame_id = self.transform.child_frame_id = base_link

    def update(self, stamp: Time, position: Vector3, orientation: frames.Quaternion,
               linear_body: Vector3, angular_body: Vector3) -> None:
        """All three at ``stamp``: ``position`` / ``orientation`` in map, the twist in base_link
        (floats, numpy's included; no conversion: sim_uav runs this per UAV at each pose)."""
        odom = self.odometry
        odom.header.stamp = self.pose.header.stamp = self.transform.header.stamp = stamp
        pose = odom.pose.pose
        pose.position.x, pose.position.y, pose.position.z = position
        o = pose.orientation
        o.x, o.y, o.z, o.w = orientation
        tw = odom.twist.twist
        tw.linear.x, tw.linear.y, tw.linear.z = linear_body
        tw.angular.x, tw.angular.y, tw.angular.z = angular_body
        self.pose.pose = pose
        tr = self.transform.transform.translation
        tr.x, tr.y, tr.z = pose.position.x, pose.position.y, pose.position.z
        self.transform.transform.rotation = o


def odometry_pose(msg: Any) -> tuple[tuple[float, float, float], float]:
    """Position in map and ENU yaw of a nav_msgs/Odometry (rclpy's, or the tuples of
    :func:`sar_common.cdr.decode_odometry`)."""
    return pose_position_yaw(msg.pose.pose)


def pose_position_yaw(pose: Any) -> tuple[tuple[float, float, float], float]:
    """Position and ENU yaw of a geometry_msgs/Pose (a PoseStamped's ``pose``, rclpy's or rosbags')."""
    p, q = pose.position, pose.orientation
    return (p.x, p.y, p.z), frames.yaw_from_quaternion(q.x, q.y, q.z, q.w)


def odometry_velocity_enu(msg: Any, yaw: float) -> tuple[float, float, float]:
    """The ENU velocity of a nav_msgs/Odometry whose twist is in its heading-only base_link
    (REP-105), rotated by ``yaw`` (:func:`odometry_pose`)."""
    lin = msg.twist.twist.linear
    vx, vy = frames.body_to_map_velocity(lin.x, lin.y, yaw)
    return vx, vy, lin.z


def camera_capture(stamp: Time, uav_id: str, sequence: int, position: Vector3,
                   orientation: frames.Quaternion, camera: CameraSpec) -> CameraCapture:
    """A ``camera/capture``: the optical frame's pose in map (:func:`sar_common.frames.
    camera_optical_orientation` for a nadir camera), FOV and image size of ``camera``."""
    msg = CameraCapture()
    msg.header.stamp = stamp
    msg.header.frame_id = names.MAP_FRAME
    msg.uav_id, msg.sequence = uav_id, int(sequence)
    p = msg.camera_pose
    p.position.x, p.position.y, p.position.z = (float(c) for c in position)
    p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w = (float(c) for c in orientation)
    msg.camera_model = camera.name
    msg.horizontal_fov, msg.vertical_fov = camera.horizontal_fov, camera.vertical_fov
    msg.image_width, msg.image_height = camera.image_width, camera.image_height
    return msg


def static_transform(parent: str, child: str, rotation: frames.Quaternion = frames.IDENTITY) -> TransformStamped:
    """A ``/tf_static`` entry ``parent -> child`` at the same origin."""
    tf = TransformStamped()
    tf.header.frame_id, tf.child_frame_id = parent, child
    r = tf.transform.rotation
    r.x, r.y, r.z, r.w = (float(c) for c in rotation)
    return tf


def point_poses(points: Sequence[Sequence[float]], stamp: Time, frame_id: str = names.MAP_FRAME) -> PoseArray:
    """geometry_msgs/PoseArray of (x, y, z) points (identity orientations)."""
    msg = PoseArray()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    for x, y, z in points:
        pose = Pose()
        pose.position.x, pose.position.y, pose.position.z = float(x), float(y), float(z)
        pose.orientation.w = 1.0
        msg.poses.append(pose)
    return msg


def rgb8_image(image: np.ndarray, stamp: Time, frame_id: str) -> Image:
    """sensor_msgs/Image (rgb8) of an (H, W, 3) array (through ``array.array``: fast)."""
    pixels = np.ascontiguousarray(image, dtype=np.uint8)
    msg = Image()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.height, msg.width = pixels.shape[:2]
    msg.encoding = "rgb8"
    msg.step = 3 * msg.width
    data = array.array("B")
    data.frombytes(pixels.tobytes())
    msg.data = data
    return msg


def pinhole_camera_info(width: int, height: int, intrinsics: tuple[float, float, float, float],
                        stamp: Time, frame_id: str) -> CameraInfo:
    """CameraInfo of an ideal pinhole (no distortion) with ``(fx, fy, cx, cy)`` [px]."""
    fx, fy, cx, cy = intrinsics
    info = CameraInfo()
    info.header.stamp = stamp
    info.header.frame_id = frame_id
    info.width, info.height = int(width), int(height)
    info.distortion_model = "plumb_bob"
    info.d = [0.0] * 5
    info.k = [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0]
    info.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    info.p = [fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0]
    return info
