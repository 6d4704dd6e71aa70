"""Health of the telemetry beyond the heartbeat: stale position, and TIMESYNC.

Plain Python, no I/O.

Staleness: an autopilot can keep its heartbeat while its position stream stops (an
estimator reset, a saturated link that drops the big messages first, a stream rate set to
0 by another GCS). The heartbeat says "link up" and the stack would fly on a position that
no longer moves. :class:`StalenessMonitor` turns "the last GLOBAL_POSITION_INT is older
than ``timeout``" into a state with transitions to report.

TIMESYNC (MAVLink common): a request carries ``tc1 = 0`` and the sender's time ``ts1``
[ns]; the answer carries the responder's time in ``tc1`` and the request's ``ts1`` back.
:class:`TimeSync` makes the requests, answers the autopilot's, and estimates the round
trip and the offset of the autopilot's clock from ours, keeping the sample with the
shortest round trip of the recent ones (the least queueing, so the best offset).
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass


class StalenessMonitor:
    def __init__(self, timeout: float) -> None:
        if not (math.isfinite(timeout) and timeout > 0):
            raise ValueError(f"position timeout must be a positive number, got {timeout!r}")
        self.timeout = timeout
        self.stale = False
        self.stale_since: float | None = None
        self.episodes = 0

    def age(self, now: float, last_rx: float | None, link_up_since: float | None) -> float:
        """Seconds without a position: since the last one, else since the link came up."""
        ref = last_rx if last_rx is not None else link_up_since
        return math.inf if ref is None else max(0.0, now - ref)

    def update(self, now: float, last_rx: float | None, link_up_since: float | None) -> str | None:
        """The new state after a check: "stale", "fresh" on a transition, else None.
        Without a link (``link_up_since`` None) nothing is stale: the heartbeat loss is
        reported by itself."""
        if link_up_since is None:
            stale = False
        else:
            stale = self.age(now, last_rx, link_up_since) > self.timeout
        if stale == self.stale:
            return None
        self.stale = stale
        if stale:
            self.episodes += 1
            self.stale_since = now
            return "stale"
        self.stale_since = None
        return "fresh"


@dataclass(frozen=True)
class TimeSyncSample:
    rtt_ns: int
    offset_ns: int     # autopilot clock - our clock


class TimeSync:
    def __init__(self, window: int = 10) -> None:
        self._outstanding: deque[int] = deque(maxlen=8)
        self._samples: deque[TimeSyncSample] = deque(maxlen=max(1, window))
        self.requests_sent = 0
        self.replies_received = 0
        self.requests_answered = 0

    def request(self, now_ns: int) -> int:
        """The ``ts1`` of a new request (send TIMESYNC(tc1=0, ts1=this))."""
        self._outstanding.append(int(now_ns))
        self.requests_sent += 1
        return int(now_ns)

    def on_timesync(self, tc1: int, ts1: int, now_ns: int) -> tuple[int, int] | None:
        """Handle a received TIMESYNC: the (tc1, ts1) to send back for a request, None for
        an answer (which updates the estimate when it answers one of ours)."""
        if tc1 == 0:
            self.requests_answered += 1
            return int(now_ns), int(ts1)
        if ts1 in self._outstanding:
            self._outstanding.remove(ts1)
            rtt = int(now_ns) - int(ts1)
            if rtt >= 0:
                self.replies_received += 1
                # The remote stamped tc1 about half way through the round trip.
                self._samples.append(TimeSyncSample(rtt, int(tc1) - (int(ts1) + rtt // 2)))
        return None

    @property
    def best(self) -> TimeSyncSample | None:
        return min(self._samples, key=lambda s: s.rtt_ns) if self._samples else None

    @property
    def rtt_ms(self) -> float | None:
        b = self.best
        return None if b is None else b.rtt_ns * 1e-6

    @property
    def offset_s(self) -> float | None:
        b = self.best
        return None if b is None else b.offset_ns * 1e-9
