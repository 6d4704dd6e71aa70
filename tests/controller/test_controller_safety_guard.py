"""Unit tests of the setpoint guard (sar_common.safety)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from sar_common.presets import uav_limits
from sar_common.safety import (
    CEILING, GEOFENCE, GEOFENCE_BRAKE, GEOFENCE_RETURN, MIN_HEIGHT, NAN_POSITION, NAN_SETPOINT, SPEED_LIMIT,
    TERRAIN_UNKNOWN, VERTICAL_SPEED_LIMIT, YAW_RATE_LIMIT, SafetyLimits, SetpointGuard,
)

UAV = uav_limits("matrice_210_v2")
SQUARE = np.array([[0.0, 0.0], [1000.0, 0.0], [1000.0, 1000.0], [0.0, 1000.0]])


def flat(x, y):
    return np.zeros(np.broadcast(np.asarray(x), np.asarray(y)).shape)


def guard(terrain=flat, h_min=35.0, ceiling=math.inf, fence=SQUARE, margin=0.0, horizon=0.5):
    return SetpointGuard(SafetyLimits(h_min, ceiling, fence, margin), terrain, UAV, horizon)


def test_safe_setpoint_passes_unchanged():
    g = guard()
    r = g.check(np.array([500.0, 500.0, 60.0]), np.array([5.0, 2.0, -1.0]), 0.3)
    assert r.interventions == []
    np.testing.assert_allclose(r.velocity, [5.0, 2.0, -1.0])
    assert r.yaw_rate == 0.3
    assert g.total_interventions == 0 and g.checks == 1


def test_below_min_height_brakes_and_climbs():
    g = guard()
    r = g.check(np.array([500.0, 500.0, 30.0]), np.array([8.0, 0.0, -1.0]), 0.0)
    assert MIN_HEIGHT in r.interventions
    np.testing.assert_allclose(r.velocity, [0.0, 0.0, UAV.vertical_speed_max])
    assert g.counts[MIN_HEIGHT] == 1


def test_predicted_descent_below_min_height_is_caught():
    # At 37 m descending at 3 m/s: 0.5 s hold + braking at 2.8 m/s^2 sinks 3.1 m -> below 35 m.
    r = guard().check(np.array([500.0, 500.0, 37.0]), np.array([0.0, 0.0, -3.0]), 0.0)
    assert MIN_HEIGHT in r.interventions
    # At 40 m the same descent stays above 35 m.
    r = guard().check(np.array([500.0, 500.0, 40.0]), np.array([0.0, 0.0, -3.0]), 0.0)
    assert r.interventions == []


def test_rising_terrain_ahead_within_braking_distance_is_caught():
    # A 30 m step 12 m ahead: at 10 m/s the braking distance (13.9 m + 5 m hold) reaches it.
    def step(x, y):
        return np.where(np.asarray(x) >= 512.0, 30.0, 0.0) + 0.0 * np.asarray(y)
    g = guard(terrain=step)
    r = g.check(np.array([500.0, 500.0, 50.0]), np.array([10.0, 0.0, 0.0]), 0.0)
    assert MIN_HEIGHT in r.interventions
    np.testing.assert_allclose(r.velocity[:2], 0.0)
    # Flying away from the step is fine.
    r = g.check(np.array([500.0, 500.0, 50.0]), np.array([-10.0, 0.0, 0.0]), 0.0)
    assert r.interventions == []


def test_geofence_removes_outward_component():
    g = guard()
    # Near the east edge flying north-east: the east component goes, the north one stays.
    r = g.check(np.array([995.0, 500.0, 60.0]), np.array([6.0, 6.0, 0.0]), 0.0)
    assert GEOFENCE in r.interventions
    assert abs(r.velocity[0]) < 1e-9
    assert r.velocity[1] == pytest.approx(6.0)


def test_geofence_corner_removes_all_horizontal_motion():
    g = guard()
    # Heading into the north-east corner: the normal there is diagonal, nothing is left.
    r = g.check(np.array([998.0, 998.0, 60.0]), np.array([7.0, 7.0, 0.0]), 0.0)
    assert GEOFENCE in r.interventions
    np.testing.assert_allclose(r.velocity[:2], 0.0, atol=1e-9)


def test_geofence_brakes_when_sliding_is_not_enough():
    # A fence with a narrow notch: sliding along the notch's edge would cross its other edge.
    notch = np.array([[0, 0], [1000, 0], [1000, 1000], [520, 1000], [500, 40], [480, 1000], [0, 1000]], float)
    g = guard(fence=notch)
    r = g.check(np.array([511.9, 69.1, 60.0]), np.array([-7.63, -2.41, 0.0]), 0.0)
    assert GEOFENCE in r.interventions and GEOFENCE_BRAKE in r.interventions
    np.testing.assert_allclose(r.velocity[:2], 0.0)


def test_geofence_margin_shrinks_the_fence():
    g = guard(margin=50.0)
    r = g.check(np.array([940.0, 500.0, 60.0]), np.array([8.0, 0.0, 0.0]), 0.0)
    assert GEOFENCE in r.interventions
    assert r.velocity[0] <= 1e-9


def test_outside_the_fence_flies_back_in():
    g = guard()
    r = g.check(np.array([1020.0, 500.0, 60.0]), np.array([3.0, 0.0, 0.0]), 0.0)
    assert GEOFENCE_RETURN in r.interventions
    assert r.velocity[0] < 0.0 and abs(r.velocity[1]) < 1e-9


def test_ceiling_no_climb_above_and_slowed_climb_below():
    g = guard(ceiling=100.0)
    r = g.check(np.array([500.0, 500.0, 101.0]), np.array([0.0, 0.0, 2.0]), 0.0)
    assert CEILING in r.interventions and r.velocity[2] == 0.0
    r = g.check(np.array([500.0, 500.0, 99.0]), np.array([0.0, 0.0, 5.0]), 0.0)
    assert CEILING in r.interventions and 0.0 <= r.velocity[2] < 5.0
    # The slowed climb, held for the horizon then braked, stops at the ceiling.
    vz, a = r.velocity[2], abs(UAV.vertical_accel_min)
    assert 99.0 + vz * 0.5 + vz * vz / (2 * a) <= 100.0 + 1e-6
    # Descending at the ceiling is allowed.
    r = g.check(np.array([500.0, 500.0, 101.0]), np.array([0.0, 0.0, -1.0]), 0.0)
    assert r.interventions == []


def test_terrain_clearance_wins_over_the_ceiling():
    g = guard(ceiling=20.0)
    r = g.check(np.array([500.0, 500.0, 25.0]), np.array([0.0, 0.0, 0.0]), 0.0)
    assert MIN_HEIGHT in r.interventions and "ceiling_conflict" in r.interventions
    assert r.velocity[2] == UAV.vertical_speed_max


def test_vehicle_limits_are_clipped():
    g = guard()
    r = g.check(np.array([500.0, 500.0, 60.0]), np.array([30.0, 40.0, 9.0]), 5.0)
    assert {SPEED_LIMIT, VERTICAL_SPEED_LIMIT, YAW_RATE_LIMIT} <= set(r.interventions)
    assert math.hypot(r.velocity[0], r.velocity[1]) == pytest.approx(UAV.horizontal_speed_max)
    assert r.velocity[2] == UAV.vertical_speed_max
    assert r.yaw_rate == pytest.approx(UAV.yaw_rate_max)


def test_nan_position_gives_hover_and_nan_setpoint_is_replaced():
    g = guard()
    r = g.check(np.array([np.nan, 500.0, 60.0]), np.array([5.0, 0.0, 0.0]), 0.1)
    assert r.interventions == [NAN_POSITION]
    np.testing.assert_array_equal(r.velocity, 0.0)
    assert r.yaw_rate == 0.0
    r = g.check(np.array([500.0, 500.0, 60.0]), np.array([np.nan, 2.0, np.inf]), float("nan"))
    assert NAN_SETPOINT in r.interventions
    assert np.all(np.isfinite(r.velocity)) and math.isfinite(r.yaw_rate)
    assert r.velocity[1] == 2.0


def test_unknown_terrain_forbids_descent():
    def unknown(x, y):
        return np.full(np.broadcast(np.asarray(x), np.asarray(y)).shape, np.nan)
    r = guard(terrain=unknown).check(np.array([500.0, 500.0, 60.0]), np.array([2.0, 0.0, -2.0]), 0.0)
    assert TERRAIN_UNKNOWN in r.interventions
    assert r.velocity[2] == 0.0


def test_counts_accumulate_per_kind():
    g = guard()
    for _ in range(3):
        g.check(np.array([500.0, 500.0, 30.0]), np.array([0.0, 0.0, 0.0]), 0.0)
    g.check(np.array([995.0, 500.0, 60.0]), np.array([6.0, 0.0, 0.0]), 0.0)
    assert g.counts[MIN_HEIGHT] == 3
    assert g.total_interventions == sum(g.counts.values()) >= 4


@pytest.mark.parametrize("kwargs", [
    {"min_height_above_terrain": float("nan")},
    {"min_height_above_terrain": -1.0},
    {"min_height_above_terrain": 35.0, "max_altitude": float("nan")},
    {"min_height_above_terrain": 35.0, "geofence": np.zeros((2, 2))},
    {"min_height_above_terrain": 35.0, "geofence": np.array([[0, 0], [1, 0], [np.nan, 1]])},
    {"min_height_above_terrain": 35.0, "margin": -1.0},
])
def test_bad_limits_are_refused(kwargs):
    with pytest.raises(ValueError):
        SafetyLimits(**kwargs)


def test_margin_larger_than_the_fence_is_refused():
    with pytest.raises(ValueError, match="no flight area"):
        guard(fence=np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]]), margin=20.0)


NO_FLY = np.array([[400.0, 400.0], [600.0, 400.0], [600.0, 600.0], [400.0, 600.0]])


def no_fly_guard(margin: float = 0.0) -> SetpointGuard:
    return SetpointGuard(SafetyLimits(35.0, math.inf, SQUARE, margin, (NO_FLY,)), flat, UAV, 0.5)


def test_no_fly_zone_is_a_hole_in_the_geofence():
    g = no_fly_guard()
    assert not g.inside_fence(500.0, 500.0) and g.inside_fence(300.0, 500.0)
    # Flying east at the zone's west edge: the eastward component goes, the northward stays.
    r = g.check(np.array([395.0, 500.0, 60.0]), np.array([6.0, 6.0, 0.0]), 0.0)
    assert GEOFENCE in r.interventions
    assert abs(r.velocity[0]) < 1e-9 and r.velocity[1] == pytest.approx(6.0)
    # Flying away from it is untouched.
    assert no_fly_guard().check(np.array([395.0, 500.0, 60.0]), np.array([-6.0, 0.0, 0.0]), 0.0).interventions == []


def test_inside_a_no_fly_zone_flies_out_by_the_nearest_edge():
    r = no_fly_guard().check(np.array([590.0, 500.0, 60.0]), np.array([-3.0, 0.0, 0.0]), 0.0)
    assert GEOFENCE_RETURN in r.interventions
    assert r.velocity[0] > 0.0 and abs(r.velocity[1]) < 1e-9  # east edge is 10 m away


def test_no_fly_margin_grows_the_zone_and_zones_need_a_fence():
    assert not no_fly_guard(margin=20.0).inside_fence(385.0, 500.0)
    with pytest.raises(ValueError, match="need a geofence"):
        SafetyLimits(35.0, math.inf, None, 0.0, (NO_FLY,))
    with pytest.raises(ValueError, match="no-fly zone"):
        SafetyLimits(35.0, math.inf, SQUARE, 0.0, (np.array([[0.0, 0.0], [1.0, 1.0]]),))


def _numpy_predicted_path(g: SetpointGuard, position: np.ndarray, velocity: np.ndarray) -> np.ndarray:
    """The guard's predicted path as whole-array numpy (how it was computed until the
    per-point version): linspace over the hold and brake time, clip, minimum."""
    speed = math.hypot(velocity[0], velocity[1])
    a_h = abs(g.uav.horizontal_accel_min)
    vz = float(velocity[2])
    a_z = g.uav.vertical_accel_max if vz < 0 else abs(g.uav.vertical_accel_min)
    t_end = g.horizon_s + max(speed / a_h, abs(vz) / a_z if a_z > 0 else 0.0)
    reach = speed * g.horizon_s + speed * speed / (2.0 * a_h)
    n = max(2, int(math.ceil(reach / g.sample_spacing)) + 1, int(math.ceil(t_end / 0.25)) + 1)
    t = np.linspace(0.0, t_end, n)
    tb = np.clip(t - g.horizon_s, 0.0, None)

    def travelled(v0: float, decel: float) -> np.ndarray:
        hold = v0 * np.minimum(t, g.horizon_s)
        if decel <= 0 or v0 == 0:
            return hold + v0 * tb
        tt = np.minimum(tb, abs(v0) / decel)
        return hold + v0 * tt - math.copysign(0.5 * decel, v0) * tt * tt

    d_h, d_z = travelled(speed, a_h), travelled(vz, a_z)
    direction = velocity[:2] / speed if speed > 1e-9 else np.zeros(2)
    return np.column_stack([position[0] + d_h * direction[0], position[1] + d_h * direction[1], position[2] + d_z])


@pytest.mark.parametrize("horizon", [0.0, 0.5, 3.0])
def test_predicted_path_equals_the_whole_array_arithmetic(horizon: float) -> None:
    g = guard(horizon=horizon)
    rng = np.random.default_rng(int(10 * horizon))
    for _ in range(2000):
        position = rng.uniform(-2000.0, 2000.0, 3)
        velocity = rng.uniform(-25.0, 25.0, 3) * rng.choice([0.0, 1e-10, 0.01, 1.0], 3)
        np.testing.assert_array_equal(np.column_stack(g._predicted_path(position, velocity)),
                                      _numpy_predicted_path(g, position, velocity))
