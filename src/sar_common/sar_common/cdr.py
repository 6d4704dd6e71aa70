"""ROS messages read from their serialized (CDR) bytes, for raw subscriptions.

Every lockstep step's odometry reaches three nodes (controller, coverage, planner) and
its setpoint the simulator; the viz node reads the pose. rclpy's conversion of a message
into its Python objects cost each reader about as much CPU as the rest of the delivery
(``bench/bench_message_cost.py`` measures both). Those readers subscribe with
``raw=True`` and decode here with rosbags' typestore of the Jazzy message definitions:
plain dataclasses with the same field names (``msg.header.stamp.sec``,
``msg.pose.pose.position.x``) in about a tenth of the time, and a clear error for bytes
that are not the type (truncated, another encapsulation, a string without its
terminator). No rclpy here.
"""
from __future__ import annotations

from functools import lru_cache
from typing import Any


class CdrDecodeError(ValueError):
    """Bytes that are not a serialized message of the expected type."""


@lru_cache(maxsize=1)
def _typestore() -> Any:
    from rosbags.typesys import Stores, get_typestore  # ~0.1 s: loaded by the first reader only

    return get_typestore(Stores.ROS2_JAZZY)


def decode(data: bytes, type_name: str) -> Any:
    """The message ``type_name`` (e.g. ``nav_msgs/msg/Odometry``) serialized in ``data``."""
    try:
        return _typestore().deserialize_cdr(data, type_name)
    except Exception as exc:  # noqa: BLE001 - rosbags raises SerdeError, struct and index errors alike
        raise CdrDecodeError(f"{len(data)} bytes are no {type_name}: {exc}") from None


ODOMETRY = "nav_msgs/msg/Odometry"
TWIST_STAMPED = "geometry_msgs/msg/TwistStamped"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
CLOCK = "rosgraph_msgs/msg/Clock"


def decode_odometry(data: bytes) -> Any:
    """A nav_msgs/Odometry (rosbags dataclass) from its CDR bytes."""
    return decode(data, ODOMETRY)
