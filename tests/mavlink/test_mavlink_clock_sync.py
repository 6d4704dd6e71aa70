"""Stamping telemetry with the autopilot's sample time (pure logic)."""
import numpy as np
import pytest

from mavlink_bridge.clock_sync import BootClockSync


def test_a_stall_does_not_bunch_the_stamps() -> None:
    # samples every 50 ms from boot time 10 s; the link delays each 5-25 ms; the reader
    # stalls 0.4 s at sample 40 and then takes the queued ones 1 ms apart
    rng = np.random.default_rng(1)
    boot = 10.0 + 0.05 * np.arange(100)
    offset = 1000.0
    received = boot + offset + rng.uniform(0.005, 0.025, boot.size)
    stall = (received > received[40]) & (received < received[40] + 0.4)
    received[stall] = received[40] + 0.4 + 0.001 * np.arange(stall.sum())
    sync = BootClockSync()
    stamps = np.array([sync.sample_time(b, r) for b, r in zip(boot, received)])
    assert np.diff(stamps).min() > 0.049  # receipt stamps would be 1 ms apart
    # off by at most the first sample's delay (the offset slews, it does not step)
    assert np.abs(stamps - (boot + offset)).max() < 0.026
    assert sync.steps == 1


def test_decreasing_delays_keep_stamp_differences() -> None:
    # start-up: each receipt is less delayed than the one before (30 ms down to 1 ms),
    # in 0.2 ms steps, at 50 Hz. The stamps must not follow those steps: their
    # differences stay the autopilot's within the slew bound, and they never go back.
    boot = 5.0 + 0.02 * np.arange(3000)
    delay = np.maximum(0.030 - 0.0002 * np.arange(boot.size), 0.001)
    sync = BootClockSync()
    stamps = np.array([sync.sample_time(b, 2000.0 + b + d) for b, d in zip(boot, delay)])
    diffs = np.diff(stamps)
    assert np.all(diffs > 0)
    np.testing.assert_allclose(diffs, np.diff(boot), rtol=1.01e-3, atol=1e-9)
    # the rate of the stamps changes smoothly: no velocity jump between samples
    assert np.abs(np.diff(diffs / np.diff(boot))).max() < 1e-4
    # and the offset converges to the least delay (1 ms) over the minute
    assert stamps[-1] - (2000.0 + boot[-1]) == pytest.approx(0.001, abs=0.002)
    assert sync.steps == 1


def test_far_off_estimate_steps_with_a_reason() -> None:
    sync = BootClockSync()
    sync.sample_time(10.0, 110.3)  # the first sample was held up 300 ms
    assert sync.take_step_reason() == "first sample"
    assert sync.take_step_reason() is None
    assert sync.sample_time(10.02, 110.021) == pytest.approx(110.021)  # 299 ms off: stepped
    assert "ms off" in (sync.take_step_reason() or "")
    # a lasting rise of the delay by 80 ms (a whole 5 s window): stepped up too
    stamps = [sync.sample_time(10.02 + 0.02 * k, 110.021 + 0.02 * k + 0.08) for k in range(1, 600)]
    assert stamps[-1] == pytest.approx(110.021 + 0.02 * 599 + 0.08, abs=0.002)
    assert sync.steps == 3


def test_reboot_restarts_and_drift_is_followed() -> None:
    sync = BootClockSync(drift_rate=1e-3)
    assert sync.sample_time(100.0, 1100.01) == pytest.approx(1100.01)
    assert sync.sample_time(100.05, 1100.07) == pytest.approx(1100.06)  # 10 ms more delay: not in the stamp
    # reboot: boot time starts again near 0, with another offset
    assert sync.sample_time(0.5, 1200.52) == pytest.approx(1200.52)
    assert "reboot" in (sync.take_step_reason() or "")
    assert sync.offset == pytest.approx(1200.02)
    # the local clock runs 5e-4 s/s fast: the estimate keeps up (creep 1e-3 s/s)
    for k in range(1, 2001):
        b = 0.5 + 0.05 * k
        stamp = sync.sample_time(b, 1200.02 + b * (1 + 5e-4) + 0.002)
    assert stamp == pytest.approx(1200.02 + b * (1 + 5e-4), abs=0.015)


def test_no_boot_time_means_the_receipt() -> None:
    sync = BootClockSync()
    assert sync.sample_time(0.0, 5.0) == 5.0
    assert sync.sample_time(float("nan"), 6.0) == 6.0
    with pytest.raises(ValueError):
        BootClockSync(drift_rate=-1.0)
    with pytest.raises(ValueError):
        BootClockSync(slew_tau=0.0)


def test_odometry_stamps_go_forward_at_most_at_the_rate():
    from mavlink_bridge.clock_sync import OdometryStamps

    stamps = OdometryStamps(rate=10.0)
    # samples 20 ms apart on the autopilot, received with a constant 5 ms delay
    got = [stamps.take(0.02 * k, 100.0 + 0.02 * k + 0.005) for k in range(50)]
    taken = [t for t in got if t is not None]
    assert taken == sorted(taken) and len(set(taken)) == len(taken)
    assert 9 <= len(taken) <= 13           # 1 s of samples at 10 Hz, a burst of 2 allowed
    # when the latest sample was taken, published or not (the guard reckons from it)
    assert stamps.last_taken == pytest.approx(100.0 + 0.02 * 49 + 0.005, abs=1e-9)
    stamps.take(0.99, 100.0 + 0.99 + 0.005)
    assert stamps.last_taken == pytest.approx(100.995, abs=1e-9)
    # a sample that queued behind a 0.4 s stall of the reader keeps its time, not its receipt's
    stamps.take(1.0, 101.4 + 0.005)
    assert stamps.last_taken == pytest.approx(101.005, abs=1e-9)
    every = OdometryStamps(rate=0.0)
    assert all(every.take(0.02 * k, 100.0 + 0.02 * k) is not None for k in range(50))
    assert every.take(0.98, 101.3) is None   # the last sample again: never published twice
    assert every.take(0.96, 101.31) is None  # an older one (reordered)


def test_held_offset_is_held_within_the_tolerance():
    from mavlink_bridge.clock_sync import HeldOffset

    held = HeldOffset(tolerance=0.02)
    assert held.update(5.0) == 5.0
    assert held.update(5.015) == 5.0       # read jitter: held
    assert held.update(5.5) == 5.5         # a clock step: re-measured
