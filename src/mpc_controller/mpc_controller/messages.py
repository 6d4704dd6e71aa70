"""The controller node's inputs as the controller's types: odometry (rclpy's message, or
the tuples of :func:`sar_common.cdr.decode_odometry`) as a :class:`VehicleState`, the
planner's Path (its poses from :func:`sar_common.cdr.decode_path_poses`) as a :class:`Route`."""
from __future__ import annotations

from typing import Any

import numpy as np

from sar_common.frames import yaw_from_quaternion
from sar_common.ros.conversions import time_to_seconds
from sar_common.ros.state_msgs import odometry_pose, odometry_velocity_enu

from mpc_controller.controller import VehicleState
from mpc_controller.route_tracking import Route


def odometry_to_state(msg: Any) -> VehicleState:
    """Vehicle state in map ENU; the twist (body frame, REP-105) is rotated by the yaw."""
    position, yaw = odometry_pose(msg)
    velocity = np.array(odometry_velocity_enu(msg, yaw))
    return VehicleState(time_to_seconds(msg.header.stamp), np.array(position, dtype=float), velocity, yaw)


def poses_to_route(poses: np.ndarray, fallback_heading: float | None = None) -> Route:
    """A Route from a Path's ``(N, 7)`` poses (``x, y, z, qx, qy, qz, qw``, as
    :func:`sar_common.cdr.decode_path_poses` gives them)."""
    if len(poses) == 0:
        raise ValueError("empty route")
    headings = np.array([yaw_from_quaternion(*q) for q in poses[:, 3:7].tolist()], dtype=float)
    if len(poses) == 1 and fallback_heading is not None:
        headings[0] = fallback_heading
    return Route(np.ascontiguousarray(poses[:, :2], dtype=float), headings)
