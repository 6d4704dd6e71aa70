"""How often the bridge asks the autopilot for OFFBOARD (GUIDED) before it gives up.

Plain Python, no I/O. A refusal (a COMMAND_ACK other than ACCEPTED, or no ACK) is retried
after a delay that doubles up to ``max_delay``; after ``max_attempts`` refusals, or once
``deadline`` seconds have passed since the first request, the policy gives up. The
session then lets go of the aircraft and reports the autopilot's last answer: an
autopilot that says no to OFFBOARD five times is not going to change its mind because it
is asked 144 times, and asking forever hides the problem behind an OK status.
"""
from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class RetryPolicy:
    max_attempts: int = 5        # requests in all (the first one included)
    initial_delay: float = 0.5   # [s] before the second request
    factor: float = 2.0          # each further delay grows by this factor ...
    max_delay: float = 4.0       # [s] ... up to this
    deadline: float = 30.0       # [s] from the first request: give up after this in any case

    def validate(self) -> None:
        if not (isinstance(self.max_attempts, int) and self.max_attempts >= 1):
            raise ValueError(f"offboard max_attempts must be an integer >= 1, got {self.max_attempts!r}")
        for name in ("initial_delay", "max_delay", "deadline"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"offboard {name} must be a positive number, got {v!r}")
        if not (math.isfinite(self.factor) and self.factor >= 1.0):
            raise ValueError(f"offboard back-off factor must be >= 1, got {self.factor!r}")
        if self.max_delay < self.initial_delay:
            raise ValueError("offboard max_delay must be >= initial_delay")

    def delay(self, refusals: int) -> float:
        """The wait after the ``refusals``-th refusal (1, 2, ...)."""
        return min(self.max_delay, self.initial_delay * self.factor ** max(0, refusals - 1))


class OffboardAttempts:
    """The state of one engagement: refusals so far, the last answer, and the verdict."""

    def __init__(self, policy: RetryPolicy) -> None:
        policy.validate()
        self.policy = policy
        self.refusals = 0
        self.last_answer = ""
        self.first_request: float | None = None
        self.gave_up = False

    def started(self, now: float) -> None:
        if self.first_request is None:
            self.first_request = now

    def refused(self, now: float, answer: str) -> float | None:
        """Record a refusal; the delay before the next request, or None: give up."""
        self.started(now)
        self.refusals += 1
        self.last_answer = answer
        if self.refusals >= self.policy.max_attempts or now - self.first_request >= self.policy.deadline:
            self.gave_up = True
            return None
        wait = self.policy.delay(self.refusals)
        if now + wait - self.first_request >= self.policy.deadline:
            wait = max(0.0, self.first_request + self.policy.deadline - now)
        return wait

    def expired(self, now: float) -> bool:
        """Past the deadline without a refusal to count (no answer, no stream)."""
        if self.first_request is not None and now - self.first_request >= self.policy.deadline:
            self.gave_up = True
        return self.gave_up

    def verdict(self) -> str:
        if self.refusals:
            return f"the autopilot refused offboard {self.refusals} time(s), last: {self.last_answer}"
        return f"no offboard within {self.policy.deadline:g} s"
