"""When the autopilot took a sample, on this machine's monotonic clock (no rclpy here).

Stamping telemetry on receipt moves it by the link's delay and by every stall of the
reader: after a 0.4 s stall the queued samples arrive within milliseconds, and a UAV at
15 m/s seems to jump 6 m in no time. The autopilot's ``time_boot_ms`` says when each
sample was taken; the offset to the local clock is estimated passively, as the smallest
``receipt - boot time`` seen (the least delayed sample), allowed to creep up slowly for
clock drift and a lasting change of delay. A reboot (boot time going back) restarts it.
"""
from __future__ import annotations

import math

REBOOT_STEP_S = 1.0  # boot time going back by more than this is a reboot, not reordering


class BootClockSync:
    """Maps autopilot boot time [s] to local monotonic time [s]."""

    # 5e-5 s/s: a crystal's drift (tens of ppm). A faster creep saw-tooths the stamps between
    # the least-delayed samples (1e-3 gave 0.2 ms steps), which reads as speed noise.
    def __init__(self, drift_rate: float = 5e-5) -> None:
        if not (math.isfinite(drift_rate) and drift_rate >= 0):
            raise ValueError(f"drift_rate must be >= 0 s/s, got {drift_rate}")
        self.drift_rate = drift_rate
        self._offset: float | None = None
        self._last_boot = -math.inf

    def sample_time(self, boot_s: float, received: float) -> float:
        """Local time the sample with autopilot time ``boot_s`` was taken; ``received``
        is when it arrived. Never later than ``received``."""
        if not (math.isfinite(boot_s) and boot_s > 0 and math.isfinite(received)):
            return received  # no usable boot time: the receipt is the best we know
        observed = received - boot_s  # true offset + this sample's delay (>= 0)
        if self._offset is None or boot_s < self._last_boot - REBOOT_STEP_S:
            self._offset, self._last_boot = observed, boot_s
        else:
            creep = self.drift_rate * max(0.0, boot_s - self._last_boot)
            self._offset = min(self._offset + creep, observed)
            self._last_boot = max(self._last_boot, boot_s)
        return min(received, boot_s + self._offset)

    @property
    def offset(self) -> float | None:
        """Current estimate of local time minus boot time [s] (None before the first sample)."""
        return self._offset
