"""The controller node's inputs as the controller's types: odometry (rclpy's message, or
rosbags' from :func:`sar_common.cdr.decode_odometry`) as a :class:`VehicleState`, the
planner's Path as a :class:`Route`."""
from __future__ import annotations

from typing import Any

import numpy as np
from nav_msgs.msg import Path

from sar_common.frames import yaw_from_quaternion
from sar_common.ros.conversions import time_to_seconds
from sar_common.ros.state_msgs import odometry_pose, odometry_velocity_enu

from mpc_controller.controller import VehicleState
from mpc_controller.route_tracking import Route


def yaw_of(q) -> float:
    return yaw_from_quaternion(q.x, q.y, q.z, q.w)


def odometry_to_state(msg: Any) -> VehicleState:
    """Vehicle state in map ENU; the twist (body frame, REP-105) is rotated by the yaw."""
    position, yaw = odometry_pose(msg)
    velocity = np.array(odometry_velocity_enu(msg, yaw))
    return VehicleState(time_to_seconds(msg.header.stamp), np.array(position, dtype=float), velocity, yaw)


def path_to_route(msg: Path, fallback_heading: float | None = None) -> Route:
    """The planner's Path as a Route (headings from the pose orientations)."""
    if not msg.poses:
        raise ValueError("empty route")
    pts = np.array([[ps.pose.position.x, ps.pose.position.y] for ps in msg.poses], dtype=float)
    headings = np.array([yaw_of(ps.pose.orientation) for ps in msg.poses], dtype=float)
    if len(pts) == 1 and fallback_heading is not None:
        headings[0] = fallback_heading
    return Route(pts, headings)
