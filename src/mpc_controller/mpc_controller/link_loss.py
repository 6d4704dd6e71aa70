"""What an aircraft does when the ground station stops sending routes (no rclpy import).

The planner runs on the ground; over a radio link its routes may stop. The controller
node tells :class:`LinkLossPolicy` when the link is lost (no route covering the current
epoch for ``timeout`` wall seconds) and when a route newer than the one held arrives; in between it
asks, per step, which phase the aircraft is in, by vehicle time since the loss:

1. ``link_keep_route`` for ``keep_route_s``: the last route held (the planner's route
   reaches 30 s ahead) is flown on;
2. ``link_hold``: hold position (zero velocity through the safety guard) for ``hold_s``;
3. ``link_return_home`` if ``return_home``: a straight route back to the first position
   the controller saw, at the goal height over the terrain, then ``link_hold_home`` within
   ``home_radius`` of it; without ``return_home`` the hold lasts until the link is back.

Every phase's setpoint passes the controller's safety guard (minimum height above terrain,
geofence, ceiling) like any other.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from sar_common.parameters import param

NORMAL = "normal"
KEEP_ROUTE = "link_keep_route"
HOLD = "link_hold"
RETURN_HOME = "link_return_home"
HOLD_HOME = "link_hold_home"
PHASES = (NORMAL, KEEP_ROUTE, HOLD, RETURN_HOME, HOLD_HOME)


@dataclass(frozen=True)
class LinkLossSettings:
    """The node parameters ``link_*`` (the onboard role sets the timeout)."""

    timeout: float = field(default=0.0, metadata=param(
        "wall seconds without a route covering the epoch before the ground counts as "
        "unreachable (link-loss behaviour); 0 = off (one host)",
        name="link_loss_timeout", min_value=0.0, max_value=600.0))
    keep_route_s: float = field(default=10.0, metadata=param(
        "after a link loss, fly the last route this long [s vehicle time]",
        name="link_keep_route_time", min_value=0.0, max_value=30.0))
    hold_s: float = field(default=30.0, metadata=param(
        "then hold position this long [s]", name="link_hold_time", min_value=0.0, max_value=3600.0))
    return_home: bool = field(default=False, metadata=param(
        "then fly home (the first position seen); false: hold until the link is back", name="link_return_home"))
    home_radius: float = field(default=15.0, metadata=param(
        "home reached within this distance [m]", name="link_home_radius", min_value=0.1, max_value=1000.0))

    def __post_init__(self) -> None:
        for name in ("timeout", "keep_route_s", "hold_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"link loss {name} must be finite and >= 0, got {value}")
        if not self.home_radius > 0.0:
            raise ValueError(f"link loss home_radius must be positive, got {self.home_radius}")

    @property
    def enabled(self) -> bool:
        return self.timeout > 0.0


class LinkLossPolicy:
    """The phase of the aircraft's link-loss behaviour (see the module docstring)."""

    def __init__(self, settings: LinkLossSettings) -> None:
        self.settings = settings
        self.home: tuple[float, float] | None = None
        self.lost_at: float | None = None   # vehicle time the loss was declared
        self.losses = 0
        self.phase = NORMAL

    @property
    def lost(self) -> bool:
        return self.lost_at is not None

    def see_position(self, x: float, y: float) -> None:
        """The first position seen is home."""
        if self.home is None and math.isfinite(x) and math.isfinite(y):
            self.home = (float(x), float(y))

    def declare_lost(self, t: float) -> None:
        if self.lost_at is None:
            self.lost_at = float(t)
            self.losses += 1

    def restored(self) -> None:
        self.lost_at = None
        self.phase = NORMAL

    def phase_at(self, t: float, x: float, y: float) -> str:
        """The phase at vehicle time ``t`` and position (x, y) while the link is lost."""
        if self.lost_at is None:
            self.phase = NORMAL
            return NORMAL
        s = self.settings
        elapsed = t - self.lost_at
        if elapsed < s.keep_route_s:
            phase = KEEP_ROUTE
        elif elapsed < s.keep_route_s + s.hold_s or not s.return_home or self.home is None:
            phase = HOLD
        elif self.phase == HOLD_HOME or math.hypot(x - self.home[0], y - self.home[1]) <= s.home_radius:
            phase = HOLD_HOME
        else:
            phase = RETURN_HOME
        self.phase = phase
        return phase
