"""The token bucket that limits the bridge's odometry rate (pure logic)."""
import numpy as np
import pytest

from sar_common.rate_limit import TokenBucket


def test_a_jittery_stream_at_the_limit_passes_whole() -> None:
    # 20 Hz on a 50 Hz physics tick: intervals alternate 0.04 s / 0.06 s
    times = np.cumsum(np.tile([0.04, 0.06], 100))
    bucket = TokenBucket(20.0)
    assert sum(bucket.allow(t) for t in times) == len(times)


def test_a_faster_stream_is_held_to_the_rate() -> None:
    times = np.arange(0.0, 10.0, 0.01)  # 100 Hz for 10 s
    bucket = TokenBucket(20.0)
    passed = [t for t in times if bucket.allow(t)]
    assert 200 <= len(passed) <= 202  # 20 Hz plus at most the burst
    assert np.diff(passed).min() == pytest.approx(0.05, abs=0.011)


def test_a_burst_after_a_pause_is_bounded_and_time_going_back_adds_nothing() -> None:
    bucket = TokenBucket(10.0, burst=3.0)
    assert bucket.allow(0.0)
    assert [bucket.allow(100.0) for _ in range(5)] == [True, True, True, False, False]
    assert not bucket.allow(50.0)  # a clock step back does not refill


@pytest.mark.parametrize("rate, burst", [(0.0, 2.0), (-1.0, 2.0), (float("nan"), 2.0), (10.0, 0.5)])
def test_bad_settings_are_refused(rate: float, burst: float) -> None:
    with pytest.raises(ValueError):
        TokenBucket(rate, burst)
