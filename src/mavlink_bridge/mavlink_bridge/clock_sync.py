"""When the autopilot took a sample, on this machine's monotonic clock (no rclpy here).

Stamping telemetry on receipt moves it by the link's delay and by every stall of the
reader: after a 0.4 s stall the queued samples arrive within milliseconds, and a UAV at
15 m/s seems to jump 6 m in no time. The autopilot's ``time_boot_ms`` says when each
sample was taken; the offset to the local clock is estimated passively, as the smallest
``receipt - boot time`` seen (the least delayed sample), allowed to creep up slowly for
clock drift and a lasting change of delay.

The stamps use a second, *applied* offset that follows the estimate continuously: it
slews towards it (first order, time constant ``slew_tau``, at most ``max_slew`` s/s), so
stamp differences stay the autopilot's time differences within ``max_slew``. Stepping
it instead (a new least-delayed sample lowering the estimate by 0.2 ms) turns two
samples 20 ms apart into a 1 % velocity jump, i.e. a false acceleration. Only when the
estimate is far off (``step_threshold``), or on a reboot (boot time going back), is the
offset stepped; :meth:`BootClockSync.take_step_reason` says why, for the log.
"""
from __future__ import annotations

import math
from typing import Callable

from sar_common.rate_limit import TokenBucket

REBOOT_STEP_S = 1.0  # boot time going back by more than this is a reboot, not reordering


class BootClockSync:
    """Maps autopilot boot time [s] to local monotonic time [s], continuous and monotonic."""

    # drift_rate 5e-5 s/s: a crystal's drift (tens of ppm). max_slew 1e-3 s/s: stamp
    # intervals are off by at most 0.1 %. slew_tau 20 s: a 0.2 ms correction changes the
    # stamp rate by 1e-5 (15 m/s reads 0.15 mm/s off), not a visible acceleration.
    def __init__(self, drift_rate: float = 5e-5, max_slew: float = 1e-3, slew_tau: float = 20.0,
                 step_threshold: float = 0.05, window: float = 5.0) -> None:
        for name, value in (("drift_rate", drift_rate), ("max_slew", max_slew)):
            if not (math.isfinite(value) and 0 <= value < 0.5):
                raise ValueError(f"{name} must be in [0, 0.5) s/s, got {value}")
        for name, value in (("slew_tau", slew_tau), ("step_threshold", step_threshold), ("window", window)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be > 0, got {value}")
        self.drift_rate, self.max_slew, self.slew_tau = drift_rate, max_slew, slew_tau
        self.step_threshold, self.window = step_threshold, window
        self._estimate: float | None = None  # least-delayed offset (creeping up)
        self._applied: float | None = None   # offset the stamps use
        self._last_boot = -math.inf
        self._window_start = -math.inf       # boot time the current window of receipts began
        self._window_min = math.inf          # least observed offset in that window
        self._step_reason: str | None = None
        self.steps = 0                       # times the applied offset was stepped (first sample included)

    def sample_time(self, boot_s: float, received: float) -> float:
        """Local time the sample with autopilot time ``boot_s`` was taken; ``received``
        is when it arrived (used where there is no boot time)."""
        if not (math.isfinite(boot_s) and boot_s > 0 and math.isfinite(received)):
            return received  # no usable boot time: the receipt is the best we know
        observed = received - boot_s  # true offset + this sample's delay (>= 0)
        if self._estimate is None or self._applied is None:
            self._restart(boot_s, observed, "first sample")
        elif boot_s < self._last_boot - REBOOT_STEP_S:
            self._restart(boot_s, observed, f"autopilot reboot (boot time {self._last_boot:.3f} s -> {boot_s:.3f} s)")
        elif boot_s > self._last_boot:
            dt = boot_s - self._last_boot
            self._estimate = min(self._estimate + self.drift_rate * dt, observed)
            self._window_min = min(self._window_min, observed)
            if boot_s - self._window_start >= self.window:
                # every receipt of a whole window was late by far more than the estimate:
                # the clocks' relation changed (not a stall, which lasts less)
                if self._window_min - self._estimate > self.step_threshold:
                    self._estimate = self._window_min
                self._window_start, self._window_min = boot_s, math.inf
            error = self._estimate - self._applied
            if abs(error) > self.step_threshold:
                self._step(self._estimate, f"offset estimate {1e3 * error:+.1f} ms off: stepped")
            else:
                gain = -math.expm1(-dt / self.slew_tau)
                limit = self.max_slew * dt
                self._applied += max(-limit, min(limit, error * gain))
            self._last_boot = boot_s
        else:  # reordered or repeated sample: keep the mapping, nothing learned
            self._estimate = min(self._estimate, observed + self.drift_rate * (self._last_boot - boot_s))
        return boot_s + self._applied

    def _restart(self, boot_s: float, observed: float, why: str) -> None:
        self._estimate, self._last_boot = observed, boot_s
        self._window_start, self._window_min = boot_s, math.inf
        self._step(observed, why)

    def _step(self, offset: float, why: str) -> None:
        self._applied = offset
        self._step_reason = why
        self.steps += 1

    def take_step_reason(self) -> str | None:
        """Why the offset was last stepped, once (None if not since the last call)."""
        why, self._step_reason = self._step_reason, None
        return why

    def take_step_note(self) -> tuple[str, str] | None:
        """The (level, text) to log for the last step, once: info for the first sample's,
        warn for a later one (a reboot, or the estimate far off)."""
        why = self.take_step_reason()
        if why is None:
            return None
        return "info" if self.steps == 1 else "warn", f"autopilot clock offset set to {self.offset:.6f} s: {why}"

    @property
    def offset(self) -> float | None:
        """Offset the stamps use, local time minus boot time [s] (None before the first sample)."""
        return self._applied

    @property
    def estimate(self) -> float | None:
        """Current estimate of local time minus boot time [s] (the applied offset follows it)."""
        return self._estimate


class OdometryStamps:
    """The odometry's stamps [s, monotonic]: each position sample's :class:`BootClockSync`
    time, forward only (a repeated or older sample is not published again) and at most
    ``rate`` per second (0: every sample) through a token bucket: telemetry at about that
    rate arrives with jitter, and "one period since the last" would pass every other sample."""

    def __init__(self, rate: float) -> None:
        self.sync = BootClockSync()
        self._limit = TokenBucket(rate) if rate > 0 else None
        self._last = -math.inf
        self.last_taken = -math.inf  # when the latest sample was taken, published or not

    def take(self, boot_s: float, received: float) -> float | None:
        """The stamp of the sample taken at autopilot boot time ``boot_s``, received at
        ``received``; None if it is not to be published."""
        taken = self.last_taken = self.sync.sample_time(boot_s, received)
        if taken <= self._last or (self._limit is not None and not self._limit.allow(taken)):
            return None
        self._last = taken
        return taken


class HeldOffset:
    """An offset between two clocks held fixed: reading both per sample adds their read
    jitter to every stamp. Re-measured when it moved by more than ``tolerance`` (a clock
    step, simulated time)."""

    def __init__(self, tolerance: float = 0.02) -> None:
        self.tolerance = tolerance
        self.value: float | None = None

    def update(self, measured: float) -> float:
        if self.value is None or abs(measured - self.value) > self.tolerance:
            self.value = measured
        return self.value


def bracketed_offset(read_a: Callable[[], float], read_b: Callable[[], float], tries: int = 3,
                     good_enough: float = 1e-4) -> float:
    """``a - b`` of two clocks [s], with ``b`` read before and after ``a``: a process
    descheduled between two plain reads would put the whole pause into the offset (25 ms on
    a busy machine: a held offset re-measured wrongly for one sample, a one-sample speed
    spike in the odometry). The narrowest of up to ``tries`` brackets counts, at its middle."""
    best_width, best = math.inf, 0.0
    for _ in range(max(1, tries)):
        before = read_b()
        a = read_a()
        after = read_b()
        if after - before < best_width:
            best_width, best = after - before, a - 0.5 * (before + after)
        if best_width <= good_enough:
            break
    return best


class PositionStamps:
    """ROS stamps [s] of the autopilot's position samples: when the autopilot took each
    (:class:`OdometryStamps`, on the monotonic clock), moved onto the ROS clock by a
    :class:`HeldOffset` of ROS - monotonic time."""

    def __init__(self, rate: float) -> None:
        self.odometry = OdometryStamps(rate)
        self.ros_minus_mono = HeldOffset()

    @property
    def last_taken(self) -> float:
        """When the latest sample was taken [s, monotonic], published or not (-inf before one)."""
        return self.odometry.last_taken

    def take(self, boot_s: float, received: float,
             ros_minus_mono: Callable[[], float]) -> tuple[float | None, tuple[str, str] | None]:
        """The ROS stamp of the sample taken at autopilot boot time ``boot_s`` (None: not to
        be published) and the clock step's (level, text) to log, if any. ``ros_minus_mono``
        reads the two clocks; it is called only for a sample that is published."""
        taken = self.odometry.take(boot_s, received)
        note = self.odometry.sync.take_step_note()
        if taken is None:
            return None, note
        return taken + self.ros_minus_mono.update(ros_minus_mono()), note
