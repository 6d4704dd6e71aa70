"""ROS messages read from their serialized (CDR) bytes, for raw subscriptions.

Every lockstep step's odometry reaches the controller and its setpoint the simulator; the
planner, the coverage node and the viz node read the pose, the planner every m (a raster
of 650 kB). rclpy's conversion of a message into its Python objects cost each reader about
as much CPU as the rest of the delivery (``bench/bench_message_cost.py`` measures both).
Those readers subscribe with ``raw=True`` and decode here with rosbags' typestore of the
Jazzy message definitions, the project's own registered from their installed ``.msg``
files: plain dataclasses with the same field names (``msg.header.stamp.sec``,
``msg.pose.pose.position.x``; numeric arrays as numpy arrays) in about a tenth of the time
(an eighth for m), and a clear error for bytes that are not the type (truncated, another
encapsulation, a string without its terminator). No rclpy here.
"""
from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import Any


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


def decode_odometry(data: bytes) -> Any:
    """A nav_msgs/Odometry (rosbags dataclass) from its CDR bytes."""
    return decode(data, ODOMETRY)
