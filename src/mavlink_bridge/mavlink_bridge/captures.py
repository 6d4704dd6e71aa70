"""The autopilot's CAMERA_IMAGE_CAPTURED as the stack's captures (pure: no rclpy): which
reports are new, how many images never reached the bridge, where and when each was taken."""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from mavlink_bridge.frames import GeoFrame, yaw_from_mavlink_quaternion

CLOCK_TOLERANCE = 10.0  # [s] an exposure time further from our clock is not trusted


class ImageIndices:
    """The autopilot's image indices seen so far: repeats are dropped, gaps counted."""

    def __init__(self) -> None:
        self.last: int | None = None

    def admit(self, index: int) -> tuple[bool, int]:
        """Whether image ``index`` is new, and how many before it were never reported."""
        last = self.last
        missed = index - last - 1 if last is not None and index > last + 1 else 0
        if last is not None and index <= last and index != 0:
            return False, missed  # a repeated message (0: the autopilot restarted its count)
        self.last = index
        return True, missed


def placement(msg: Any, geo: GeoFrame) -> tuple[np.ndarray, float]:
    """Map ENU position and ENU yaw of a CAMERA_IMAGE_CAPTURED; ValueError if malformed."""
    position = geo.global_int_to_enu(msg.lat, msg.lon, msg.alt)
    yaw = yaw_from_mavlink_quaternion(msg.q)
    if not np.all(np.isfinite(position)):
        raise ValueError(f"non-finite position {position.tolist()}")
    return position, yaw


def exposure_time(time_utc_us: int, now: float) -> float:
    """The exposure's UTC time [s], or ``now`` when that is not plausible (off by more than
    CLOCK_TOLERANCE: an autopilot without GPS time)."""
    exposure = time_utc_us * 1e-6
    return exposure if math.isfinite(exposure) and abs(exposure - now) <= CLOCK_TOLERANCE else now
