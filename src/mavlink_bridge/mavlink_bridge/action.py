"""Arming, take-off, landing and mode changes (no ROS): the session's action plugin, as
MAVSDK has one. Each is a COMMAND_LONG through the session (:meth:`command_long`, with its
retries); the dialect decides the parameters (:mod:`mavlink_bridge.dialect`). A mode
other than OFFBOARD, or a landing, once accepted, lets go of the aircraft (``release``):
the session must not stream against what it just commanded."""
from __future__ import annotations

import math
from typing import Callable, Protocol

from mavlink_bridge.dialect import Dialect, Mode, set_mode_params
from mavlink_bridge.link import mavlink
from mavlink_bridge.session_types import CommandResult
from mavlink_bridge.telemetry import VehicleTelemetry

FORCE_MAGIC = 21196.0  # MAV_CMD_COMPONENT_ARM_DISARM param2: arm / disarm regardless of checks


class ActionHost(Protocol):
    """What the actions use of their session (the public API)."""

    @property
    def dialect(self) -> Dialect | None: ...

    def telemetry(self) -> VehicleTelemetry: ...

    def command_long(self, command: int, params: tuple[float, ...] | list[float] = (), *,
                     timeout: float | None = None, retries: int | None = None) -> CommandResult: ...


class Action:
    """``release(reason)`` lets go of control (the session's offboard control)."""

    def __init__(self, host: ActionHost, release: Callable[[str], None]) -> None:
        self._host = host
        self._release = release

    def arm(self, force: bool = False) -> CommandResult:
        return self._host.command_long(
            mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1.0, FORCE_MAGIC if force else 0.0)
        )

    def disarm(self, force: bool = False) -> CommandResult:
        return self._host.command_long(
            mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (0.0, FORCE_MAGIC if force else 0.0)
        )

    def set_mode(self, mode: Mode) -> CommandResult:
        dialect = self._require_dialect()
        result = self._host.command_long(mavlink.MAV_CMD_DO_SET_MODE, set_mode_params(dialect, mode))
        if result.accepted and mode is not Mode.OFFBOARD:
            self._release(f"mode {mode.value} commanded")
        return result

    def takeoff(self, height: float) -> CommandResult:
        """Take off to ``height`` metres above home (PX4: AUTO.TAKEOFF with an AMSL
        altitude; ArduPilot: GUIDED then NAV_TAKEOFF relative to home). Arm first."""
        if not (math.isfinite(height) and height > 0):
            raise ValueError(f"take-off height must be positive, got {height}")
        dialect = self._require_dialect()
        host = self._host
        t = host.telemetry()
        if dialect is Dialect.ARDUPILOT:
            if t.mode is not Mode.OFFBOARD:
                result = host.command_long(mavlink.MAV_CMD_DO_SET_MODE, set_mode_params(dialect, Mode.OFFBOARD))
                if not result.accepted:
                    return result
            return host.command_long(mavlink.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, math.nan, 0, 0, height))
        if t.home_altitude is None:
            # No guess from the current position: an aircraft not standing on its home point
            # would climb to the wrong altitude.
            return CommandResult(mavlink.MAV_CMD_NAV_TAKEOFF, None, 0, 0.0,
                                 "home altitude unknown (no HOME_POSITION yet)")
        return host.command_long(
            mavlink.MAV_CMD_NAV_TAKEOFF, (-1, 0, 0, math.nan, math.nan, math.nan, t.home_altitude + height)
        )

    def land(self) -> CommandResult:
        result = self._host.command_long(mavlink.MAV_CMD_NAV_LAND, (0, 0, 0, math.nan, math.nan, math.nan, math.nan))
        if result.accepted:
            self._release("landing commanded")
        return result

    def return_to_launch(self) -> CommandResult:
        return self.set_mode(Mode.RETURN)

    def _require_dialect(self) -> Dialect:
        dialect = self._host.dialect
        if dialect is None:
            raise RuntimeError("autopilot dialect unknown: no heartbeat yet (or set dialect explicitly)")
        return dialect
