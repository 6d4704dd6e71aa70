"""The setpoint stream's pieces, with no ROS and no I/O: the targets the session streams,
their SET_POSITION_TARGET_* encoding, and when the next one is due.

PX4 needs a steady stream (the session sends at ``setpoint_rate``); ArduPilot keeps a
GUIDED target about 3 s (GUID_TIMEOUT): the session re-sends it every
``ardupilot_refresh`` and at once whenever it changes.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from mavlink_bridge import frames
from mavlink_bridge.dialect import Dialect
from mavlink_bridge.link import mavlink


@dataclass(frozen=True)
class Target:
    kind: str                   # "velocity" | "global"
    stamp: float                # monotonic time the caller set it
    seq: int
    velocity_ned: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw_rate_ned: float = 0.0
    lat_e7: int = 0
    lon_e7: int = 0
    alt_amsl: float = 0.0
    yaw_ned: float | None = None
    mask: int = frames.MASK_VELOCITY_YAW_RATE


def velocity_target(velocity_ned, yaw_rate_ned: float, stamp: float, seq: int) -> Target:
    """A NED velocity [m/s] and yaw rate [rad/s, clockwise seen from above]; ValueError
    unless finite."""
    v = tuple(float(c) for c in velocity_ned)
    if len(v) != 3 or not all(math.isfinite(c) for c in v) or not math.isfinite(yaw_rate_ned):
        raise ValueError(f"velocity target must be 3 finite numbers and a finite yaw rate, got {velocity_ned}, {yaw_rate_ned}")
    return Target("velocity", stamp, seq, velocity_ned=v, yaw_rate_ned=float(yaw_rate_ned),
                  mask=frames.MASK_VELOCITY_YAW_RATE)


def global_target(lat_e7: int, lon_e7: int, alt_amsl: float, velocity_ned, yaw_ned: float | None,
                  stamp: float, seq: int) -> Target:
    """A geodetic position (AMSL), optionally with a NED velocity feed-forward and a yaw."""
    if not (math.isfinite(alt_amsl) and abs(lat_e7) <= 900_000_000 and abs(lon_e7) <= 1_800_000_000):
        raise ValueError("global position target out of range")
    v = (0.0, 0.0, 0.0) if velocity_ned is None else tuple(float(c) for c in velocity_ned)
    mask = frames.type_mask(position=True, velocity=velocity_ned is not None, yaw=yaw_ned is not None)
    return Target("global", stamp, seq, velocity_ned=v, lat_e7=int(lat_e7), lon_e7=int(lon_e7),
                  alt_amsl=float(alt_amsl), yaw_ned=yaw_ned, mask=mask)


def send_target(mav, target: Target, boot_ms: int, target_system: int, target_component: int) -> None:
    """Send ``target`` as SET_POSITION_TARGET_LOCAL_NED (velocity) or _GLOBAL_INT."""
    vx, vy, vz = target.velocity_ned
    if target.kind == "velocity":
        mav.set_position_target_local_ned_send(
            boot_ms, target_system, target_component, mavlink.MAV_FRAME_LOCAL_NED, target.mask,
            0.0, 0.0, 0.0, vx, vy, vz, 0.0, 0.0, 0.0, 0.0, target.yaw_rate_ned,
        )
    else:
        yaw = 0.0 if target.yaw_ned is None else target.yaw_ned
        mav.set_position_target_global_int_send(
            boot_ms, target_system, target_component, mavlink.MAV_FRAME_GLOBAL_INT, target.mask,
            target.lat_e7, target.lon_e7, target.alt_amsl, vx, vy, vz, 0.0, 0.0, 0.0, yaw, 0.0,
        )


def resend_period(dialect: Dialect | None, setpoint_rate: float, ardupilot_refresh: float) -> float:
    """Seconds between two sends of an unchanged target."""
    return ardupilot_refresh if dialect is Dialect.ARDUPILOT else 1.0 / setpoint_rate


def due(target: Target, sent_seq: int, now: float, last_send: float, period: float) -> bool:
    """Whether to send ``target`` now: it is new, or ``period`` passed since the last send."""
    return target.seq != sent_seq or now - last_send >= period
