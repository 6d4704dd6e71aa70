"""Receive stamps of the recording (no rclpy here).

Messages are stamped on receipt (``log_time_from``): with the node clock (:data:`NODE_CLOCK`:
simulated time under ``use_sim_time``, otherwise system time), or with the latest ``/clock``
the recording itself took (:data:`RECORDED_CLOCK`, :func:`clock_stamp_ns`: simulated time
without the node's own ``/clock`` subscription, whose delivery every simulated step would
cost once more); ``publish_time`` is the same receive stamp.
Under simulated time the messages that arrive before the first ``/clock`` are held in a
:class:`PreClockBuffer` and stamped with the first simulated time (when it is full they are
written with time 0). A clock that goes back by more than :data:`CLOCK_BACK_TOLERANCE_NS`
(a restarted simulation) is reported by :class:`ClockWatch`.
"""
from __future__ import annotations

from collections import deque

from sar_common import cdr

CLOCK_BACK_TOLERANCE_NS = 1_000_000_000
NODE_CLOCK = "node_clock"
RECORDED_CLOCK = "recorded_clock"
LOG_TIME_SOURCES = (NODE_CLOCK, RECORDED_CLOCK)


def clock_stamp_ns(data: bytes) -> int:
    """The time in a serialized rosgraph_msgs/Clock, in ns; CdrDecodeError for other bytes."""
    clock = cdr.decode(data, cdr.CLOCK).clock
    return int(clock.sec) * 1_000_000_000 + int(clock.nanosec)


class PreClockBuffer:
    """Messages held until the first simulated time, up to ``limit_bytes`` of payload."""

    def __init__(self, limit_bytes: int) -> None:
        if limit_bytes < 0:
            raise ValueError(f"pre-clock buffer limit must be >= 0 bytes, got {limit_bytes}")
        self.limit_bytes = limit_bytes
        self._held: deque[tuple[str, bytes]] = deque()
        self._bytes = 0

    def __len__(self) -> int:
        return len(self._held)

    @property
    def held_bytes(self) -> int:
        return self._bytes

    def hold(self, topic: str, data: bytes) -> bool:
        """Hold one message; False (and nothing held) when it would overflow the limit."""
        if self._bytes + len(data) > self.limit_bytes:
            return False
        self._held.append((topic, data))
        self._bytes += len(data)
        return True

    def drain(self) -> list[tuple[str, bytes]]:
        """Every held message, oldest first; the buffer is empty afterwards."""
        out = list(self._held)
        self._held.clear()
        self._bytes = 0
        return out


class ClockWatch:
    """The latest receive stamp written; says when the clock went back."""

    def __init__(self) -> None:
        self.last_ns = 0

    def advance(self, stamp_ns: int) -> float | None:
        """Take ``stamp_ns``; the seconds the clock went back if more than the tolerance."""
        back = self.last_ns - stamp_ns if stamp_ns + CLOCK_BACK_TOLERANCE_NS < self.last_ns else None
        self.last_ns = max(self.last_ns, stamp_ns)
        return None if back is None else back * 1e-9
