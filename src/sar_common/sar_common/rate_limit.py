"""Rate limits (no rclpy here): a token bucket for republishing a jittery stream, and
:func:`should_log` for logging a repeated event.

A limit of "at least one period since the last one passed" halves a stream that arrives at
about the limit with jitter (intervals of 0.04 s and 0.06 s against 0.05 s pass only every
other sample). A token bucket lets a short burst through and keeps the long-run rate at
most ``rate``.
"""
from __future__ import annotations

import math


class TokenBucket:
    """Passes at most ``rate`` events per second on average, bursts of up to ``burst``."""

    def __init__(self, rate: float, burst: float = 2.0) -> None:
        if not (math.isfinite(rate) and rate > 0):
            raise ValueError(f"rate must be a positive number of events per second, got {rate}")
        if not (math.isfinite(burst) and burst >= 1.0):
            raise ValueError(f"burst must be >= 1 event, got {burst}")
        self.rate = rate
        self.burst = burst
        self._tokens = 1.0
        self._last: float | None = None

    def allow(self, now: float) -> bool:
        """Whether an event at time ``now`` [s, monotonic] passes (and spends a token)."""
        if self._last is not None:
            self._tokens = min(self.burst, self._tokens + max(0.0, now - self._last) * self.rate)
        self._last = now if self._last is None else max(self._last, now)
        if self._tokens >= 1.0 - 1e-9:  # an interval of exactly one period, in floating point
            self._tokens = max(0.0, self._tokens - 1.0)
            return True
        return False


LOG_FIRST = 5     # log this many of a repeated event ...
LOG_EVERY = 100   # ... then every LOG_EVERY-th


def should_log(count: int) -> bool:
    """Whether to log the ``count``-th (1, 2, ...) of a repeated event: the first few, then
    every LOG_EVERY-th, so a fault that repeats at the stream rate does not flood the log."""
    return count <= LOG_FIRST or count % LOG_EVERY == 0
