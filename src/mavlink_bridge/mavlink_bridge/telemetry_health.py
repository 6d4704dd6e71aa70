"""The session's telemetry upkeep beyond the heartbeat (no ROS): the stream rates asked
for at link-up, HOME_POSITION requested until it arrives (each failed request reported:
without home the bridge does not arm), a stale position while the heartbeat continues
(:class:`mavlink_bridge.link_health.StalenessMonitor`), and TIMESYNC requests and answers
(:class:`mavlink_bridge.link_health.TimeSync`). The requests MAVSDK's telemetry plugin
makes with its ``set_rate_*`` calls."""
from __future__ import annotations

import math
from typing import Callable, Protocol

from mavlink_bridge.link import mavlink
from mavlink_bridge.link_health import StalenessMonitor, TimeSync
from mavlink_bridge.session_types import Channel, CommandResult, EventCallback, SessionConfig
from mavlink_bridge.telemetry import VehicleTelemetry
from sar_common.rate_limit import should_log


class RequestHost(Protocol):
    """What the upkeep uses of its session (the public API)."""

    def set_message_interval(self, message_id: int, rate_hz: float) -> CommandResult: ...

    def request_message(self, message_id: int) -> CommandResult: ...


class TelemetryHealth:
    """Driven by the session: :meth:`check` once an I/O loop, :meth:`on_timesync` for each
    TIMESYNC, :meth:`request_streams` (a worker job) at the first link-up. ``telemetry()``
    is the session's live telemetry; ``submit(job)`` runs a job on its worker thread."""

    def __init__(self, host: RequestHost, config: SessionConfig, stats: dict[str, int], channel: Channel,
                 telemetry: Callable[[], VehicleTelemetry], event: EventCallback,
                 submit: Callable[[Callable[[], None]], None]) -> None:
        self._host = host
        self.config = config
        self.stats = stats
        self._channel = channel
        self._telemetry = telemetry
        self._event = event
        self._submit = submit
        self._staleness = StalenessMonitor(config.position_timeout)
        self.timesync = TimeSync()
        self._next_timesync = -math.inf
        self._next_home_request = -math.inf
        self._home_failures = 0

    @property
    def position_stale(self) -> bool:
        return self._staleness.stale

    def position_age(self, now: float, link_up_since: float | None) -> float:
        """Seconds since the last GLOBAL_POSITION_INT (since ``link_up_since`` if none yet)."""
        return self._staleness.age(now, self._telemetry().global_time, link_up_since)

    def check(self, now: float, link_up_since: float | None) -> None:
        """Stale position, HOME_POSITION requests, TIMESYNC: on the I/O thread, once a loop.
        ``link_up_since`` is None while the link is down."""
        t = self._telemetry()
        change = self._staleness.update(now, t.global_time, link_up_since)
        if change == "stale":
            self.stats["position_stale_episodes"] += 1
            self._event("warn", f"position telemetry stale: no GLOBAL_POSITION_INT for "
                                f"{self.config.position_timeout:.1f} s while the heartbeat continues")
        elif change == "fresh":
            self._event("info", "position telemetry back")
        if self._channel.peer() is None:
            return
        if (self.config.request_streams and t.home_time is None
                and now >= self._next_home_request):
            self._next_home_request = now + self.config.home_request_period
            self._submit(self._request_home_job)
        if self.config.timesync_period > 0 and now >= self._next_timesync:
            self._next_timesync = now + self.config.timesync_period
            ts1 = self.timesync.request(int(now * 1e9))
            self._channel.send(lambda mav: mav.timesync_send(0, ts1))

    def on_timesync(self, msg, now: float) -> None:
        """A TIMESYNC from the autopilot (I/O thread): an answer to ours, or a request to answer."""
        reply = self.timesync.on_timesync(int(msg.tc1), int(msg.ts1), int(now * 1e9))
        if reply is not None:
            self._channel.send(lambda mav: mav.timesync_send(*reply))

    def request_streams(self) -> None:
        """Ask for the telemetry the bridge needs, at its rates (a worker job)."""
        rate = self.config.telemetry_rate
        for msg_id, hz in (
            (mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, rate),
            (mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, rate),
            (mavlink.MAVLINK_MSG_ID_ATTITUDE, rate),
            (mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 2.0),
            (mavlink.MAVLINK_MSG_ID_SYS_STATUS, 1.0),
            (mavlink.MAVLINK_MSG_ID_BATTERY_STATUS, 1.0),
            (mavlink.MAVLINK_MSG_ID_GPS_RAW_INT, 1.0),
            (mavlink.MAVLINK_MSG_ID_HOME_POSITION, 0.5),
        ):
            result = self._host.set_message_interval(msg_id, hz)
            if not result.accepted:
                self._event("warn", f"stream request {msg_id} @ {hz} Hz: {result.describe()}")

    def _request_home_job(self) -> None:
        """Ask for HOME_POSITION; a refusal is reported, not ignored: without home the
        bridge does not arm (:meth:`check` asks again every home_request_period)."""
        if self._telemetry().home_time is not None:
            return
        result = self._host.request_message(mavlink.MAVLINK_MSG_ID_HOME_POSITION)
        if not result.accepted and self._telemetry().home_time is None and self._channel.link_up():
            self._home_failures += 1
            self.stats["home_request_failures"] += 1
            if should_log(self._home_failures):
                self._event("warn", f"HOME_POSITION request (#{self._home_failures}): {result.describe()}; "
                                    "home unknown, not arming until the autopilot sends it")
