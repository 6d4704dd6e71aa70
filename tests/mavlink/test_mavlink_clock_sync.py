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
    assert np.all(stamps <= received)
    assert np.diff(stamps).min() > 0.025  # receipt stamps would be 1 ms apart
    # after the first few samples the error is the smallest delay seen, well under 10 ms
    assert np.abs(stamps[10:] - (boot[10:] + offset)).max() < 0.01


def test_reboot_restarts_and_drift_is_followed() -> None:
    sync = BootClockSync(drift_rate=1e-3)
    assert sync.sample_time(100.0, 1100.01) == pytest.approx(1100.01)
    assert sync.sample_time(100.05, 1100.07) == pytest.approx(1100.06)  # 10 ms more delay: not in the stamp
    # reboot: boot time starts again near 0, with another offset
    assert sync.sample_time(0.5, 1200.52) == pytest.approx(1200.52)
    assert sync.offset == pytest.approx(1200.02)
    # the local clock runs 5e-4 s/s fast: the estimate keeps up (creep 1e-3 s/s)
    for k in range(1, 2001):
        b = 0.5 + 0.05 * k
        stamp = sync.sample_time(b, 1200.02 + b * (1 + 5e-4) + 0.002)
    assert stamp == pytest.approx(1200.02 + b * (1 + 5e-4), abs=0.01)


def test_no_boot_time_means_the_receipt() -> None:
    sync = BootClockSync()
    assert sync.sample_time(0.0, 5.0) == 5.0
    assert sync.sample_time(float("nan"), 6.0) == 6.0
    with pytest.raises(ValueError):
        BootClockSync(drift_rate=-1.0)
