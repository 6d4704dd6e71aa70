"""The autopilot's CAMERA_IMAGE_CAPTURED as the stack's captures (pure: no rclpy): which
reports are new, how many images never reached the bridge, where and when each was taken."""
from __future__ import annotations

import math
from dataclasses import dataclass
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


class CaptureRejected(Exception):
    """A CAMERA_IMAGE_CAPTURED that is not published as a capture (the text says why)."""


def place(msg: Any, geo: GeoFrame | None, anchored_at_area: bool, on_ground: bool) -> tuple[np.ndarray, float]:
    """Map position and yaw of a new image report; CaptureRejected when it is not to be
    published: no search area yet (``geo`` None or not ``anchored_at_area``), a failed
    image, one taken ``on_ground`` (pass False to keep those) or a malformed report."""
    if geo is None or not anchored_at_area:
        raise CaptureRejected("no search area yet: the capture cannot be placed in map")
    if msg.capture_result != 1:
        raise CaptureRejected(f"the autopilot reports image {int(msg.image_index)} failed")
    if on_ground:
        raise CaptureRejected("taken on the ground")
    try:
        return placement(msg, geo)
    except ValueError as exc:
        raise CaptureRejected(f"malformed CAMERA_IMAGE_CAPTURED: {exc}") from None


@dataclass(frozen=True)
class Intake:
    """What becomes of one CAMERA_IMAGE_CAPTURED: ``position`` None is no capture to publish
    (a repeated report, or one ``rejected`` for the reason given)."""

    index: int
    missed: int = 0                   # images before it that never reached the bridge
    rejected: str = ""
    position: np.ndarray | None = None
    yaw: float = 0.0

    @property
    def missed_text(self) -> str:
        return f"{self.missed} image(s) before #{self.index} never reached the bridge: their coverage is not accounted"


def intake(images: ImageIndices, msg: Any, geo: GeoFrame | None, anchored_at_area: bool, on_ground: bool) -> Intake:
    """Admit the report ``msg`` to ``images`` and :func:`place` it if it is new."""
    index = int(msg.image_index)
    new, missed = images.admit(index)
    if not new:
        return Intake(index, missed)
    try:
        position, yaw = place(msg, geo, anchored_at_area, on_ground)
    except CaptureRejected as exc:
        return Intake(index, missed, rejected=str(exc))
    return Intake(index, missed, position=position, yaw=yaw)


def capture_time(time_utc_us: int, now_utc: float, sim_now: float | None) -> float:
    """A capture's stamp [s]: the simulated time ``sim_now`` when it runs (no relation to
    UTC), else the :func:`exposure_time`."""
    return sim_now if sim_now is not None else exposure_time(time_utc_us, now_utc)
