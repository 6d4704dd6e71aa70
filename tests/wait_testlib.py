"""The suite's one bounded wait: poll a condition, never sleep a fixed time (no rclpy here).

Every bound on a wait for something that should happen is stretched by
``SAR_TEST_WAIT_SCALE`` (default 3, at least 1; :func:`scaled`): a bound is chosen with
a margin on the machine it was written on, and a slower or busier one must not fail a test
that would pass there. A wait that ends early costs nothing more; only a failure is
reported later. Observation windows (nothing must happen for N seconds) are not scaled:
they are fixed spins (``spin_for``), not waits for a condition.
"""
from __future__ import annotations

import math
import os
import time
from collections.abc import Callable


def _wait_scale() -> float:
    raw = os.environ.get("SAR_TEST_WAIT_SCALE", "3")
    try:
        value = float(raw)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value >= 1.0):
        raise RuntimeError(f"SAR_TEST_WAIT_SCALE must be a number >= 1, got {raw!r}")
    return value


WAIT_SCALE = _wait_scale()


def scaled(timeout: float) -> float:
    """``timeout`` [s] of a wait for a condition, stretched by ``SAR_TEST_WAIT_SCALE``."""
    return timeout * WAIT_SCALE


def wait_until(predicate: Callable[[], object], timeout: float, poll: float = 0.02) -> bool:
    """Whether ``predicate()`` became true within ``scaled(timeout)`` wall seconds (checked
    every ``poll`` s, and once more at the end)."""
    deadline = time.monotonic() + scaled(timeout)
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(poll)
    return bool(predicate())


def stays_false(predicate: Callable[[], object], seconds: float, poll: float = 0.02) -> bool:
    """Whether ``predicate()`` stayed false for ``seconds`` (not scaled: an observation window)."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if predicate():
            return False
        time.sleep(poll)
    return not predicate()
