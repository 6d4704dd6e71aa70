"""Frame geometry of the stack's vehicles (pure: no rclpy), shared by sim_uav, the MAVLink
bridge, the planners, the controllers and the report.

Frames (REP-103/105):

- ``map``: ENU. A heading-only vehicle frame ``<uav>/base_link`` is the map frame rotated
  by the yaw about z (x forward, y left, z up: FLU).
- ``<uav>/camera_optical``: a nadir camera at the base_link origin, REP-103 optical
  convention (z along the viewing direction, x to the image's right, y to its bottom).
  z points down (body -z); the image **width** axis (x, spanning the preset's
  ``horizontal_fov``) lies across track, pointing to the body's right (body -y); the
  image height axis (y) lies along track with the top of the image towards the nose
  (y = body -x). As a rotation: 180 deg about the body axis (1, -1, 0)/sqrt(2).

Quaternions are (x, y, z, w) tuples.
"""
from __future__ import annotations

import math

import numpy as np

from sar_common.names import MAP_FRAME

Quaternion = tuple[float, float, float, float]

_H = math.sqrt(0.5)
# Orientation of camera_optical in base_link.
BODY_TO_CAMERA_OPTICAL: Quaternion = (_H, -_H, 0.0, 0.0)
IDENTITY: Quaternion = (0.0, 0.0, 0.0, 1.0)


class SetpointFrameError(ValueError):
    """A velocity setpoint in a frame that is neither ``map`` nor the UAV's base_link."""


def yaw_quaternion(yaw: float) -> Quaternion:
    """Rotation by ``yaw`` about z."""
    return (0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw))


def yaw_from_quaternion(x: float, y: float, z: float, w: float) -> float:
    """ENU yaw (rotation about z, ZYX convention) of the orientation ``(x, y, z, w)``."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def rotation_from_quaternion(q) -> np.ndarray:
    """3x3 rotation matrix of the quaternion ``(x, y, z, w)``, normalised first; a zero or
    non-finite one is refused (ValueError). The formula, not scipy's ``Rotation``: importing
    scipy.spatial cost each node that needs this about 0.3 s of its start."""
    x, y, z, w = (float(c) for c in np.asarray(q, dtype=float).reshape(4))
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    if not math.isfinite(norm) or norm < 1e-6:
        raise ValueError(f"invalid orientation quaternion {[x, y, z, w]} (zero or not finite)")
    x, y, z, w = x / norm, y / norm, z / norm, w / norm
    return np.array(
        [
            [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - z * w), 2.0 * (x * z + y * w)],
            [2.0 * (x * y + z * w), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - x * w)],
            [2.0 * (x * z - y * w), 2.0 * (y * z + x * w), 1.0 - 2.0 * (x * x + y * y)],
        ]
    )


def quat_multiply(a: Quaternion, b: Quaternion) -> Quaternion:
    """Hamilton product ``a * b`` (apply ``b`` first, then ``a``)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    )


def rotate(q: Quaternion, v: tuple[float, float, float]) -> tuple[float, float, float]:
    """Vector ``v`` rotated by the unit quaternion ``q``."""
    qx, qy, qz, qw = q
    vx, vy, vz = v
    # t = 2 q_vec x v; v' = v + w t + q_vec x t
    tx = 2.0 * (qy * vz - qz * vy)
    ty = 2.0 * (qz * vx - qx * vz)
    tz = 2.0 * (qx * vy - qy * vx)
    return (
        vx + qw * tx + (qy * tz - qz * ty),
        vy + qw * ty + (qz * tx - qx * tz),
        vz + qw * tz + (qx * ty - qy * tx),
    )


def camera_optical_orientation(yaw: float) -> Quaternion:
    """Orientation of the nadir optical frame in map for a vehicle heading ``yaw``."""
    return quat_multiply(yaw_quaternion(yaw), BODY_TO_CAMERA_OPTICAL)


def map_to_body_velocity(vx: float, vy: float, yaw: float) -> tuple[float, float]:
    """ENU horizontal velocity expressed in base_link (x forward, y left)."""
    c, s = math.cos(yaw), math.sin(yaw)
    return c * vx + s * vy, -s * vx + c * vy


def body_to_map_velocity(vx: float, vy: float, yaw: float) -> tuple[float, float]:
    """base_link horizontal velocity expressed in ENU."""
    c, s = math.cos(yaw), math.sin(yaw)
    return c * vx - s * vy, s * vx + c * vy


def heading_body_twist(yaw: float, velocity_enu: tuple[float, float, float] | list[float], yaw_rate: float
                       ) -> tuple[Quaternion, tuple[float, float, float], tuple[float, float, float]]:
    """Orientation, linear and angular twist in base_link (REP-105 odometry) of a
    heading-only vehicle: the ENU velocity rotated into base_link, ``angular.z`` = yaw rate."""
    bvx, bvy = map_to_body_velocity(velocity_enu[0], velocity_enu[1], yaw)
    return yaw_quaternion(yaw), (bvx, bvy, velocity_enu[2]), (0.0, 0.0, yaw_rate)


def setpoint_velocity_enu(frame_id: str, base_link: str, vx: float, vy: float, yaw: float) -> tuple[float, float]:
    """The horizontal ENU velocity of a ``setpoint/velocity`` in ``frame_id``: ``map`` (or
    empty) as is, ``base_link`` rotated by the current ``yaw``; SetpointFrameError otherwise."""
    if frame_id in ("", MAP_FRAME):
        return vx, vy
    if frame_id == base_link:
        return body_to_map_velocity(vx, vy, yaw)
    raise SetpointFrameError(f"setpoint in frame '{frame_id}' (expected '{MAP_FRAME}' or '{base_link}')")
