"""The MAVLink bridge node's bookkeeping (pure: no rclpy): where ``map`` is anchored and
the latest position for the guard, the node's counters and which repeated warnings to
log, the pre-arm record, and one ROS setpoint through the guard into NED."""
from __future__ import annotations

import dataclasses
import math
import threading
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from sar_common import frames as enu_frames
from sar_common.geodesy import GeoAnchor
from sar_common.rate_limit import should_log

from mavlink_bridge import frames
from mavlink_bridge.link import mavlink
from mavlink_bridge.setpoint_gate import SetpointGate

STATE_MAX_AGE = 1.0      # [s] older telemetry is no position for the guard
SEARCH_AREA, HOME_POSITION = "search_area", "home_position"   # anchor sources
COUNTERS = ("setpoints_received", "setpoints_forwarded", "setpoints_dropped", "bad_frame", "launch_failures",
            "captures_published", "captures_dropped", "images_missed", "prearm_refusals")


class MapAnchor:
    """The geodetic frame of ``map`` (the search area's anchor; the autopilot's home until
    it arrives) and the latest ENU state; shared by the MAVLink and the ROS threads."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._geo: frames.GeoFrame | None = None
        self._source = ""
        self._state: frames.EnuState | None = None
        self._state_time = -math.inf   # received [s, monotonic]
        self._taken_time = -math.inf   # sampled by the autopilot [s, monotonic]

    def set_search_area(self, anchor: GeoAnchor) -> bool:
        """Anchor at the search area; whether the anchor changed."""
        with self._lock:
            changed = self._geo is None or self._geo.anchor != anchor
            self._geo = frames.GeoFrame(anchor)
            self._source = SEARCH_AREA
        return changed

    def set_home(self, t: Any) -> bool:
        """Anchor at the HOME_POSITION of telemetry ``t`` unless anchored already; whether it did."""
        with self._lock:
            if self._geo is not None:
                return False
            self._geo = frames.GeoFrame(GeoAnchor(t.home_latitude, t.home_longitude, t.home_altitude))
            self._source = HOME_POSITION
        return True

    def frame(self) -> tuple[frames.GeoFrame | None, str]:
        """The frame and its source ('' before any)."""
        with self._lock:
            return self._geo, self._source

    def set_state(self, state: frames.EnuState, received: float, taken: float | None = None) -> None:
        """The latest state, received at ``received`` and sampled by the autopilot at
        ``taken`` [s, monotonic] (None: at receipt)."""
        with self._lock:
            self._state, self._state_time = state, received
            self._taken_time = received if taken is None else min(taken, received)

    def fresh_state(self, now: float) -> frames.EnuState | None:
        """The latest state, None if received more than STATE_MAX_AGE [s, monotonic] before
        ``now``; dead-reckoned to ``now`` from when it was taken, by at most STATE_MAX_AGE:
        the guard judges a setpoint from where the aircraft is, not from where it was (at
        8 m/s, telemetry 0.5 s old is 4 m behind)."""
        with self._lock:
            state, received, taken = self._state, self._state_time, self._taken_time
        if state is None or now - received > STATE_MAX_AGE:
            return None
        return dead_reckoned(state, min(now - taken, STATE_MAX_AGE))


def dead_reckoned(state: frames.EnuState, age: float) -> frames.EnuState:
    """``state``'s position and yaw moved on by ``age`` [s] at its velocity and yaw rate
    (what the guard and the base_link frame use; the rest is kept). A negative age, a
    stamp slightly ahead of the local clock, counts as 0."""
    if not age > 0.0:
        return state
    return dataclasses.replace(state, position=state.position + state.velocity * age,
                               yaw=frames.wrap_pi(state.yaw + state.yaw_rate * age))


class Counters:
    """The node's counters (``mavlink/status``) and the drops they count, each reason
    logged at a falling rate (:func:`sar_common.rate_limit.should_log`)."""

    def __init__(self) -> None:
        self.counts: dict[str, int] = dict.fromkeys(COUNTERS, 0)
        self._reasons: dict[str, int] = {}

    def drop(self, why: str, counter: str = "setpoints_dropped") -> int | None:
        """Count a drop; the reason's number when it is to be logged, else None."""
        self.counts[counter] += 1
        n = self._reasons[why] = self._reasons.get(why, 0) + 1
        return n if should_log(n) else None


class PrearmRecord:
    """The last pre-arm reasons (for the status) and which to log: each new set once."""

    def __init__(self) -> None:
        self.reasons: list[str] = []
        self._logged: list[str] = []

    def record(self, reasons: list[str]) -> tuple[str, str] | None:
        """Keep ``reasons`` ([] = pass); the (level, text) to log, if any."""
        self.reasons = reasons
        if not reasons:
            was_failing, self._logged = bool(self._logged), []
            return ("info", "pre-arm checks pass") if was_failing else None
        if reasons == self._logged:
            return None
        self._logged = reasons
        return "warn", "not arming, pre-arm checks fail: " + "; ".join(reasons)


@dataclass(frozen=True)
class GuardedSetpoint:
    """A ROS setpoint after the guard: ``drop`` says why it is not sent ('' = sent)."""

    drop: str = ""
    bad_frame: bool = False
    velocity_ned: np.ndarray = field(default_factory=lambda: np.zeros(3))
    yaw_rate_ned: float = 0.0
    warnings: tuple[str, ...] = ()   # the guard's interventions worth logging


def guard_setpoint(gate: SetpointGate, frame: str, base_link: str, linear: tuple[float, float, float],
                   yaw_rate: float, state: frames.EnuState | None) -> GuardedSetpoint:
    """An ENU velocity setpoint (``frame`` map, '' or ``base_link``) through ``gate`` at the
    current ``state`` (None: none fresh), as the NED target the session streams."""
    if frame == base_link and state is None:
        return GuardedSetpoint(drop="base_link setpoint without a current heading")
    try:
        vx, vy = enu_frames.setpoint_velocity_enu(frame, base_link, linear[0], linear[1],
                                                  state.yaw if state is not None else 0.0)
    except enu_frames.SetpointFrameError as exc:
        return GuardedSetpoint(drop=str(exc), bad_frame=True)
    v = np.array([vx, vy, linear[2]], dtype=float)
    position = state.position if state is not None else np.full(3, np.nan)
    result = gate.check(position, v, yaw_rate)
    if not result.forwarded:
        return GuardedSetpoint(drop="no search area / terrain yet: not flying without geofence and terrain")
    warnings = tuple(
        f"guard '{kind}' (#{gate.counts[kind]}): setpoint {np.round(v, 2).tolist()} / {yaw_rate:.2f} -> "
        f"{np.round(result.velocity, 2).tolist()} / {result.yaw_rate:.2f} at {np.round(position, 1).tolist()}"
        for kind in result.interventions if should_log(gate.counts[kind]))
    return GuardedSetpoint(velocity_ned=frames.enu_to_ned(result.velocity),
                           yaw_rate_ned=frames.yaw_rate_enu_to_ned(result.yaw_rate), warnings=warnings)


def battery_readings(t: Any) -> tuple[float, float, float, bool]:
    """sensor_msgs/BatteryState's voltage, current (negative while discharging), percentage
    (NaN when unknown) and ``present`` of the autopilot's telemetry ``t``."""
    nan = float("nan")
    return (float(t.battery_voltage) if t.battery_voltage is not None else nan,
            -float(t.battery_current) if t.battery_current is not None else nan,
            float(t.battery_remaining) if t.battery_remaining is not None else nan,
            t.battery_voltage is not None)


def gps_fix(t: Any) -> bool:
    """Whether ``gps/fix`` reports a fix: without GPS_RAW_INT the position is the
    autopilot's estimate, called a fix."""
    return t.gps_fix_type is None or t.gps_fix_type >= mavlink.GPS_FIX_TYPE_2D_FIX


def command_reply(result: Any, what: str) -> tuple[bool, str]:
    """A service's (success, message) for a session call's result: a command result (with
    ``accepted`` and ``describe()``) or a plain truth value, described as ``what``."""
    success = bool(result.accepted) if hasattr(result, "accepted") else bool(result)
    return success, result.describe() if hasattr(result, "describe") else what


def log_at(logger: Any, level: str, text: str) -> None:
    """Log ``text`` on ``logger`` (an rclpy logger) at level error | warn | info, one call
    site per severity (rclpy refuses one site logging at several)."""
    if level == "error":
        logger.error(text)
    elif level == "warn":
        logger.warning(text)
    else:
        logger.info(text)
