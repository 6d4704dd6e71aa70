"""A token-bucket rate limit for republishing a jittery stream (no rclpy here).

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
