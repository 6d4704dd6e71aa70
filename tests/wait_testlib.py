"""The suite's one bounded wait: poll a condition, never sleep a fixed time (no rclpy here)."""
from __future__ import annotations

import time
from collections.abc import Callable


def wait_until(predicate: Callable[[], object], timeout: float, poll: float = 0.02) -> bool:
    """Whether ``predicate()`` became true within ``timeout`` wall seconds (checked every
    ``poll`` s, and once more at the end)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(poll)
    return bool(predicate())
