"""Kinematics of the simulated multirotor: Table 2 limits, first-order response, determinism."""
from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sar_common.presets import uav_limits, uav_names
from sim_uav.kinematics import (
    HOVER,
    Setpoint,
    VehicleState,
    interpolate,
    max_horizontal_accel,
    step,
    step_flagged,
    wrap_angle,
)

PRESETS = ["matrice_210_v2", "mavic_2_enterprise_dual"]
EPS = 1e-9


@pytest.mark.parametrize("preset, v_h_max, v_up, v_down", [
    ("matrice_210_v2", 10.0, 5.0, -3.0), ("mavic_2_enterprise_dual", 8.0, 3.0, -2.0)])  # Table 2
def test_full_setpoints_settle_at_the_table_2_speeds(preset, v_h_max, v_up, v_down):
    assert preset in uav_names()
    limits = uav_limits(preset)
    for vz_command, vz_expected in ((40.0, v_up), (-40.0, v_down)):
        state = VehicleState(x=0.0, y=0.0, z=100.0, vx=0.0, vy=0.0, vz=0.0, yaw=0.0)
        for _ in range(300):  # 30 s at 0.1 s
            state = step(state, Setpoint(40.0, 30.0, vz_command, 0.0), limits, 0.1, 0.7)
        assert math.hypot(state.vx, state.vy) == pytest.approx(v_h_max, abs=1e-6)
        assert state.vz == pytest.approx(vz_expected, abs=1e-6)


big = st.floats(min_value=-40.0, max_value=40.0, allow_nan=False)
setpoints = st.builds(Setpoint, vx=big, vy=big, vz=big, yaw_rate=st.floats(-10.0, 10.0))


@st.composite
def initial_states(draw, limits):
    speed = draw(st.floats(0.0, limits.horizontal_speed_max))
    heading = draw(st.floats(-math.pi, math.pi))
    return VehicleState(
        x=draw(st.floats(-1e3, 1e3)),
        y=draw(st.floats(-1e3, 1e3)),
        z=draw(st.floats(0.0, 500.0)),
        vx=speed * math.cos(heading),
        vy=speed * math.sin(heading),
        vz=draw(st.floats(limits.vertical_speed_min, limits.vertical_speed_max)),
        yaw=draw(st.floats(-math.pi, math.pi)),
    )


def check_transition(a: VehicleState, b: VehicleState, limits, dt: float) -> None:
    """Every Table 2 limit, computed from two consecutive states only."""
    a_abs = max_horizontal_accel(limits)
    assert b.horizontal_speed <= limits.horizontal_speed_max + EPS
    assert limits.vertical_speed_min - EPS <= b.vz <= limits.vertical_speed_max + EPS
    ax, ay, az = (b.vx - a.vx) / dt, (b.vy - a.vy) / dt, (b.vz - a.vz) / dt
    assert math.hypot(ax, ay) <= a_abs + 1e-6
    speed_rate = (b.horizontal_speed - a.horizontal_speed) / dt
    assert limits.horizontal_accel_min - 1e-6 <= speed_rate <= limits.horizontal_accel_max + 1e-6
    if a.horizontal_speed > 1e-6:
        along = (ax * a.vx + ay * a.vy) / a.horizontal_speed
        assert limits.horizontal_accel_min - 1e-6 <= along <= limits.horizontal_accel_max + 1e-6
    assert limits.vertical_accel_min - 1e-6 <= az <= limits.vertical_accel_max + 1e-6
    yaw_rate = wrap_angle(b.yaw - a.yaw) / dt
    assert abs(yaw_rate) <= limits.yaw_rate_max + 1e-6
    assert abs(b.yaw_rate) <= limits.yaw_rate_max + EPS
    # positions integrate the velocities (trapezoid: constant acceleration in the step)
    assert b.x == pytest.approx(a.x + 0.5 * (a.vx + b.vx) * dt, abs=1e-9)
    assert b.y == pytest.approx(a.y + 0.5 * (a.vy + b.vy) * dt, abs=1e-9)
    assert b.t == pytest.approx(a.t + dt)


@pytest.mark.parametrize("preset", PRESETS)
@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_limits_hold_under_random_setpoints(preset, data):
    limits = uav_limits(preset)
    dt = data.draw(st.floats(0.02, 0.5))
    tau = data.draw(st.floats(0.3, 1.5))
    state = data.draw(initial_states(limits))
    commands = data.draw(st.lists(setpoints, min_size=1, max_size=40))
    for command in commands:
        nxt, rejected = step_flagged(state, command, limits, dt, tau)
        assert not rejected
        check_transition(state, nxt, limits, dt)
        state = nxt


@pytest.mark.parametrize("preset", PRESETS)
def test_full_speed_turn_respects_lateral_limit(preset):
    """A setpoint whose direction spins at omega_max: centripetal acceleration stays bounded."""
    limits = uav_limits(preset)
    dt, tau = 0.1, 0.7
    v = limits.horizontal_speed_max
    state = VehicleState(vx=v)
    heading = 0.0
    for _ in range(300):
        heading += limits.yaw_rate_max * dt
        command = Setpoint(v * math.cos(heading), v * math.sin(heading), 0.0, limits.yaw_rate_max)
        nxt = step(state, command, limits, dt, tau)
        check_transition(state, nxt, limits, dt)
        state = nxt
    # the vehicle cannot follow the setpoint's tight circle at full speed
    assert state.horizontal_speed < v


def test_nan_setpoint_is_rejected_and_flown_as_hover():
    limits = uav_limits("matrice_210_v2")
    state = VehicleState(z=50.0, vx=5.0, vz=1.0, yaw_rate=0.3)
    for bad in (
        Setpoint(float("nan"), 0.0, 0.0, 0.0),
        Setpoint(0.0, 0.0, float("inf"), 0.0),
        Setpoint(1.0, 1.0, 0.0, float("nan")),
    ):
        got, rejected = step_flagged(state, bad, limits, 0.1, 0.7)
        assert rejected
        assert got == step(state, HOVER, limits, 0.1, 0.7)
        assert all(math.isfinite(v) for v in (got.x, got.vx, got.vz, got.yaw))
    _, rejected = step_flagged(state, Setpoint(1.0, 0.0, 0.0, 0.0), limits, 0.1, 0.7)
    assert not rejected


@pytest.mark.parametrize("tau", [0.5, 0.7, 1.0])
def test_small_step_response_is_first_order(tau):
    """A step too small to saturate reaches 63 % of its size after about tau."""
    limits = uav_limits("matrice_210_v2")
    dt = 0.01
    size = 0.2
    state = VehicleState(z=30.0)
    command = Setpoint(size, 0.0, size, 0.0)
    t63 = None
    for _ in range(int(5 * tau / dt)):
        state = step(state, command, limits, dt, tau)
        if t63 is None and state.vx >= (1.0 - math.exp(-1.0)) * size:
            t63 = state.t
            assert state.vz == pytest.approx(state.vx)
    assert t63 == pytest.approx(tau, abs=1.5 * dt)
    assert state.vx == pytest.approx(size * (1.0 - math.exp(-state.t / tau)), rel=1e-6)


@pytest.mark.parametrize("preset", PRESETS)
def test_large_steps_saturate_at_the_acceleration_limits(preset):
    limits = uav_limits(preset)
    dt, tau = 0.1, 0.5
    v_max = limits.horizontal_speed_max
    state = VehicleState(z=50.0)
    steps = 0
    while state.vx < 0.99 * v_max:
        state = step(state, Setpoint(100.0, 0.0, 0.0, 0.0), limits, dt, tau)
        steps += 1
        assert steps < 1000
    # accelerating takes at least v / a_h_max; the setpoint itself was clipped to v_max
    assert steps * dt >= 0.99 * v_max / limits.horizontal_accel_max - 1e-9
    for _ in range(200):
        state = step(state, Setpoint(100.0, 0.0, 0.0, 0.0), limits, dt, tau)
    assert state.vx == pytest.approx(v_max, rel=1e-6)
    # braking to hover is bounded by a_h_min
    braking = 0
    while state.horizontal_speed > 0.01:
        state = step(state, HOVER, limits, dt, tau)
        braking += 1
        assert braking < 1000
    assert braking * dt >= (v_max - 0.01) / abs(limits.horizontal_accel_min) - 1e-9
    # climbing saturates at a_v_max and v_v_max
    climb = VehicleState(z=10.0)
    climb2 = step(climb, Setpoint(0.0, 0.0, 100.0, 0.0), limits, dt, tau)
    assert climb2.vz == pytest.approx(limits.vertical_accel_max * dt)
    for _ in range(200):
        climb2 = step(climb2, Setpoint(0.0, 0.0, 100.0, 0.0), limits, dt, tau)
    assert climb2.vz == pytest.approx(limits.vertical_speed_max)


def test_yaw_integrates_clipped_rate_and_wraps():
    limits = uav_limits("mavic_2_enterprise_dual")  # 30 deg/s
    state = VehicleState(z=20.0, yaw=3.0)
    state = step(state, Setpoint(0.0, 0.0, 0.0, 5.0), limits, 0.5, 0.7)
    assert state.yaw_rate == pytest.approx(limits.yaw_rate_max)
    assert state.yaw == pytest.approx(wrap_angle(3.0 + limits.yaw_rate_max * 0.5))
    assert -math.pi <= state.yaw <= math.pi
    assert state.yaw < 0.0  # wrapped through +pi


def test_ground_stops_descent():
    limits = uav_limits("matrice_210_v2")
    state = VehicleState(z=0.5, vz=-2.0)
    for _ in range(20):
        state = step(state, Setpoint(0.0, 0.0, -3.0, 0.0), limits, 0.1, 0.7, ground_z=0.0)
        assert state.z >= 0.0
    assert state.z == 0.0 and state.vz == 0.0


def test_deterministic_bit_identical():
    limits = uav_limits("matrice_210_v2")
    commands = [Setpoint(math.sin(0.1 * i) * 12, math.cos(0.07 * i) * 9, math.sin(0.03 * i) * 4, 0.5) for i in range(500)]

    def run():
        state = VehicleState(z=40.0)
        out = []
        for command in commands:
            state = step(state, command, limits, 0.1, 0.7)
            out.append(state)
        return out

    first, second = run(), run()
    assert [s.__dict__ for s in first] == [s.__dict__ for s in second]
    assert all(
        math.copysign(1, a.x) == math.copysign(1, b.x) and a.x.hex() == b.x.hex() and a.yaw.hex() == b.yaw.hex()
        for a, b in zip(first, second)
    )


def test_interpolate_is_exact_inside_a_step():
    limits = uav_limits("matrice_210_v2")
    dt = 0.4
    before = VehicleState(x=1.0, y=2.0, z=30.0, vx=3.0, vy=-1.0, vz=0.5, yaw=0.2)
    after = step(before, Setpoint(8.0, 4.0, 2.0, 1.0), limits, dt, 0.7)
    assert interpolate(before, after, before.t) == before
    assert interpolate(before, after, after.t) == after
    # two half steps at the same (constant) acceleration reach the same point
    mid = interpolate(before, after, 0.25 * dt)
    ax = (after.vx - before.vx) / dt
    assert mid.x == pytest.approx(before.x + before.vx * 0.25 * dt + 0.5 * ax * (0.25 * dt) ** 2)
    assert mid.vx == pytest.approx(before.vx + ax * 0.25 * dt)
    assert mid.yaw == pytest.approx(before.yaw + after.yaw_rate * 0.25 * dt)


def test_bad_step_arguments_are_refused():
    limits = uav_limits("matrice_210_v2")
    with pytest.raises(ValueError):
        step(VehicleState(), HOVER, limits, 0.0, 0.7)
    with pytest.raises(ValueError):
        step(VehicleState(), HOVER, limits, 0.1, float("nan"))


@pytest.mark.parametrize("yaw", [0.0, 0.7, -2.5, math.pi])
def test_camera_optical_frame_matches_the_coverage_model(yaw):
    """Captures carry the optical pose the coverage model assumes: z down, x (image width)
    to the body's right, image top towards the heading."""
    from coverage_tracker.sensing import nadir_optical_rotation

    from sar_common import frames

    q = frames.camera_optical_orientation(yaw)
    columns = [frames.rotate(q, axis) for axis in ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))]
    expected = nadir_optical_rotation(yaw)
    for i, column in enumerate(columns):
        assert column == pytest.approx(tuple(expected[:, i]), abs=1e-12)
    # and the static base_link -> camera_optical transform is the same rotation at yaw 0
    assert frames.camera_optical_orientation(0.0) == pytest.approx(frames.BODY_TO_CAMERA_OPTICAL)


def test_body_velocity_round_trip():
    from sar_common import frames

    bx, by = frames.map_to_body_velocity(3.0, 4.0, math.pi / 2)
    assert (bx, by) == pytest.approx((4.0, -3.0))
    assert frames.body_to_map_velocity(bx, by, math.pi / 2) == pytest.approx((3.0, 4.0))
