"""The controller node's inputs as the controller's types: odometry (decoded from its raw
bytes by :mod:`sar_common.odometry_cdr`) as a :class:`VehicleState`, the planner's Path as a
:class:`Route`."""
from __future__ import annotations

import numpy as np
from nav_msgs.msg import Path

from sar_common.frames import yaw_from_quaternion
from sar_common.odometry_cdr import OdometrySample

from mpc_controller.controller import VehicleState
from mpc_controller.route_tracking import Route


def yaw_of(q) -> float:
    return yaw_from_quaternion(q.x, q.y, q.z, q.w)


def odometry_to_state(sample: OdometrySample) -> VehicleState:
    """Vehicle state in map ENU; the twist (body frame, REP-105) is rotated by the yaw."""
    yaw = sample.yaw
    return VehicleState(sample.stamp, np.array(sample.position, dtype=float), np.array(sample.velocity_enu(yaw)), yaw)


def path_to_route(msg: Path, fallback_heading: float | None = None) -> Route:
    """The planner's Path as a Route (headings from the pose orientations)."""
    if not msg.poses:
        raise ValueError("empty route")
    pts = np.array([[ps.pose.position.x, ps.pose.position.y] for ps in msg.poses], dtype=float)
    headings = np.array([yaw_of(ps.pose.orientation) for ps in msg.poses], dtype=float)
    if len(pts) == 1 and fallback_heading is not None:
        headings[0] = fallback_heading
    return Route(pts, headings)
