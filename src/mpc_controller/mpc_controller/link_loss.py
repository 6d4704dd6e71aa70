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


FOLLOW, STALE, RESTORED = "follow", "stale", "restored"   # what a route means to LinkWatch


class LinkWatch:
    """The controller node's wall-clock bookkeeping around a :class:`LinkLossPolicy`
    (monotonic seconds): when the link counts as lost and when a route ends the loss.

    Lockstep: lost when the pending odometry has waited ``timeout`` for a route covering its
    epoch; free running: when no route at all came for ``timeout``. A route planned after
    the one held ends the loss; it need not cover the odometry in hand: while lost the
    aircraft answers at once, so simulated time runs ahead of the planner, and waiting for a
    covering route could outlast the mission. Back in lockstep the next odometry waits for
    the planner to catch up, and no new loss is declared for ``catch_up_s``.
    """

    def __init__(self, policy: LinkLossPolicy, lockstep: bool, catch_up_s: float, epoch_eps: float) -> None:
        self.policy = policy
        self.lockstep = lockstep
        self.catch_up_s = catch_up_s
        self.epoch_eps = epoch_eps
        self.waiting_since: float | None = None    # the pending odometry's wait began
        self.last_route_wall: float | None = None
        self.epoch_at_loss: float | None = None    # the held route's epoch when the link was lost
        self.catch_up_until = 0.0                  # no new loss before this
        self.home_route_set = False

    def on_route(self, epoch: float, now: float) -> str:
        """A route of ``epoch`` arrived at ``now``: FOLLOW it, ignore a STALE one (from
        before the loss, delivered late) or follow it as the loss's end (RESTORED)."""
        self.last_route_wall = now
        if not self.policy.lost:
            return FOLLOW
        if self.epoch_at_loss is not None and epoch <= self.epoch_at_loss + self.epoch_eps:
            return STALE
        self.policy.restored()
        self.home_route_set = False
        self.waiting_since = now  # the link timeout counts again from now
        self.catch_up_until = now + self.catch_up_s
        return RESTORED

    def timed_out(self, now: float, pending: bool) -> bool:
        """Whether the link counts as lost at ``now`` (``pending``: an odometry waits)."""
        if now < self.catch_up_until:
            return False
        timeout = self.policy.settings.timeout
        if self.lockstep:
            return pending and self.waiting_since is not None and now - self.waiting_since >= timeout
        return self.last_route_wall is not None and now - self.last_route_wall >= timeout

    def declare_lost(self, t: float, route_epoch: float | None) -> None:
        """Lost at vehicle time ``t`` holding the route of ``route_epoch``."""
        self.epoch_at_loss = route_epoch
        self.policy.declare_lost(t)

    def home_route(self, phase: str, x: float, y: float) -> tuple[tuple[float, float], tuple[float, float]] | None:
        """The straight route home from (x, y), once per return (None otherwise)."""
        if phase != RETURN_HOME or self.home_route_set or self.policy.home is None:
            return None
        self.home_route_set = True
        return (x, y), self.policy.home
