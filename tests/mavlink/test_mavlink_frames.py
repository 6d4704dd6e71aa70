"""ENU <-> NED, yaw, attitude, geodetic conversions and SET_POSITION_TARGET type masks."""
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mavlink_bridge import frames
from sar_common.frames import yaw_quaternion
from mavlink_bridge.link import mavlink
from sar_common.geodesy import GeoAnchor

finite = st.floats(-1e4, 1e4, allow_nan=False)
angle = st.floats(-math.pi, math.pi, allow_nan=False)


def test_enu_ned_axes():
    # east, north, up in ENU are y, x, -z in NED
    assert np.allclose(frames.enu_to_ned([1.0, 0.0, 0.0]), [0.0, 1.0, 0.0])
    assert np.allclose(frames.enu_to_ned([0.0, 1.0, 0.0]), [1.0, 0.0, 0.0])
    assert np.allclose(frames.enu_to_ned([0.0, 0.0, 1.0]), [0.0, 0.0, -1.0])
    batch = np.array([[1.0, 2.0, 3.0], [-4.0, 5.0, -6.0]])
    assert np.allclose(frames.enu_to_ned(batch), [[2.0, 1.0, -3.0], [5.0, -4.0, 6.0]])
    with pytest.raises(ValueError):
        frames.enu_to_ned([1.0, 2.0])


@given(finite, finite, finite)
def test_enu_ned_round_trip(x, y, z):
    v = np.array([x, y, z])
    assert np.allclose(frames.ned_to_enu(frames.enu_to_ned(v)), v)
    assert np.allclose(frames.frd_to_flu(frames.flu_to_frd(v)), v)


def test_yaw_conventions():
    # ENU yaw 0 = east = NED yaw +90 deg; ENU north (pi/2) = NED 0; ENU west = NED -90 deg
    assert frames.yaw_enu_to_ned(0.0) == pytest.approx(math.pi / 2)
    assert frames.yaw_enu_to_ned(math.pi / 2) == pytest.approx(0.0)
    assert frames.yaw_enu_to_ned(math.pi) == pytest.approx(-math.pi / 2)
    assert frames.yaw_rate_enu_to_ned(0.3) == -0.3  # CCW from above = negative NED rate
    assert frames.heading_cdeg(frames.yaw_enu_to_ned(math.pi)) == 27000  # west
    assert frames.heading_cdeg(frames.yaw_enu_to_ned(math.pi / 2)) == 0    # north


@given(angle)
def test_yaw_round_trip(yaw):
    back = frames.yaw_ned_to_enu(frames.yaw_enu_to_ned(yaw))
    assert math.isclose(math.remainder(back - yaw, 2 * math.pi), 0.0, abs_tol=1e-9)


@settings(max_examples=200)
@given(st.floats(-1.2, 1.2), st.floats(-1.2, 1.2), angle)
def test_attitude_ned_to_enu(roll, pitch, yaw_ned):
    q = frames.attitude_ned_to_enu_quaternion(roll, pitch, yaw_ned)
    assert math.isclose(sum(c * c for c in q), 1.0, rel_tol=1e-9)
    # The body's forward axis is the same physical direction in both conventions.
    rot = frames.rotation_from_quaternion(q)
    fwd_enu = rot @ [1.0, 0.0, 0.0]
    fwd_ned = np.array([math.cos(pitch) * math.cos(yaw_ned), math.cos(pitch) * math.sin(yaw_ned), -math.sin(pitch)])
    assert np.allclose(fwd_enu, frames.ned_to_enu(fwd_ned), atol=1e-9)
    # FLU left = -(FRD right); FRD right axis in NED from the ZYX rotation.
    cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw_ned), math.sin(yaw_ned)
    right_ned = np.array([cy * sp * sr - sy * cr, sy * sp * sr + cy * cr, cp * sr])
    assert np.allclose(rot @ [0.0, 1.0, 0.0], -frames.ned_to_enu(right_ned), atol=1e-9)
    # Euler relation: ENU yaw = pi/2 - NED yaw, FLU pitch = -FRD pitch, roll unchanged.
    r2, p2, y2 = frames.enu_quaternion_to_attitude_ned(q)
    assert r2 == pytest.approx(roll, abs=1e-9) and p2 == pytest.approx(pitch, abs=1e-9)
    assert math.remainder(y2 - yaw_ned, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)


def test_level_attitude_is_a_heading_quaternion():
    q = frames.attitude_ned_to_enu_quaternion(0.0, 0.0, 0.0)  # facing north
    assert np.allclose(q, yaw_quaternion(math.pi / 2))


def test_type_masks_match_mavlink_constants():
    m = mavlink
    ignore_pos = m.POSITION_TARGET_TYPEMASK_X_IGNORE | m.POSITION_TARGET_TYPEMASK_Y_IGNORE | m.POSITION_TARGET_TYPEMASK_Z_IGNORE
    ignore_vel = m.POSITION_TARGET_TYPEMASK_VX_IGNORE | m.POSITION_TARGET_TYPEMASK_VY_IGNORE | m.POSITION_TARGET_TYPEMASK_VZ_IGNORE
    ignore_acc = m.POSITION_TARGET_TYPEMASK_AX_IGNORE | m.POSITION_TARGET_TYPEMASK_AY_IGNORE | m.POSITION_TARGET_TYPEMASK_AZ_IGNORE
    assert frames.MASK_VELOCITY_YAW_RATE == ignore_pos | ignore_acc | m.POSITION_TARGET_TYPEMASK_YAW_IGNORE
    assert frames.MASK_VELOCITY_YAW_RATE == 1479  # ArduPilot's documented velocity + yaw-rate mask
    assert frames.MASK_POSITION_VELOCITY == ignore_acc | m.POSITION_TARGET_TYPEMASK_YAW_IGNORE | m.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
    assert frames.MASK_POSITION_VELOCITY_YAW_RATE == ignore_acc | m.POSITION_TARGET_TYPEMASK_YAW_IGNORE
    assert frames.MASK_POSITION_YAW == ignore_vel | ignore_acc | m.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
    with pytest.raises(ValueError):
        frames.type_mask(velocity=True, yaw=True, yaw_rate=True)
    with pytest.raises(ValueError):
        frames.type_mask(yaw=True)


@given(st.booleans(), st.booleans(), st.booleans(), st.sampled_from([(False, False), (True, False), (False, True)]))
def test_type_mask_round_trip(pos, vel, acc, yaws):
    if not (pos or vel or acc):
        return
    mask = frames.type_mask(position=pos, velocity=vel, acceleration=acc, yaw=yaws[0], yaw_rate=yaws[1])
    used = frames.fields_in_use(mask)
    assert (used.position, used.velocity, used.acceleration, used.yaw, used.yaw_rate) == (pos, vel, acc, *yaws)
    assert not mask & frames.FORCE_SET


def test_geodetic_round_trip_and_scale():
    anchor = GeoAnchor(45.2368, 14.2031, 312.0)
    geo = frames.GeoFrame(anchor)
    lat, lon, alt = geo.enu_to_global_int((1000.0, -500.0, 80.0))
    back = geo.global_int_to_enu(lat, lon, int(round(alt * 1000)))
    # degE7 quantisation is about 1 cm
    assert np.allclose(back, [1000.0, -500.0, 80.0], atol=0.02)
    assert alt == pytest.approx(392.0, abs=1e-9)  # AMSL = anchor altitude + map z, exactly
    # map z is AMSL minus the anchor altitude (the DEM's datum), not the tangent-plane up
    # coordinate, which drops by about 8 cm at 1 km.
    _, _, up = anchor.to_enu(*geo.enu_to_geodetic((1000.0, 0.0, 0.0)))
    assert geo.geodetic_to_enu(*geo.enu_to_geodetic((1000.0, 0.0, 0.0)))[2] == pytest.approx(0.0, abs=1e-9)
    assert float(up) == pytest.approx(-1000.0**2 / (2 * 6.371e6), rel=0.02)
    # 1e-4 deg of latitude is about 11.1 m north
    north = geo.global_int_to_enu(int(round(45.2369 * 1e7)), int(round(14.2031 * 1e7)), 312_000)
    assert north[1] == pytest.approx(11.12, abs=0.05) and abs(north[0]) < 0.01
    with pytest.raises(ValueError):
        geo.enu_to_geodetic((float("nan"), 0.0, 0.0))


def test_enu_state_from_telemetry():
    from mavlink_bridge.telemetry import VehicleTelemetry

    anchor = GeoAnchor(45.0, 14.0, 100.0)
    geo = frames.GeoFrame(anchor)
    t = VehicleTelemetry()
    assert frames.enu_state(t, geo) is None
    lat, lon, alt = geo.enu_to_geodetic((30.0, 40.0, 25.0))
    t.latitude, t.longitude, t.altitude_amsl = lat, lon, alt
    t.velocity_ned = (2.0, -1.0, 0.5)            # north 2, west 1, descending 0.5
    t.heading = math.radians(270.0)              # no ATTITUDE yet: level, facing west
    assert abs(frames.enu_state(t, geo).yaw) == pytest.approx(math.pi)
    t.roll, t.pitch, t.yaw = 0.0, 0.0, math.pi    # facing south
    t.body_rates_frd = (0.0, 0.0, 0.2)            # turning clockwise
    s = frames.enu_state(t, geo)
    assert np.allclose(s.position, [30.0, 40.0, 25.0], atol=1e-6)
    assert np.allclose(s.velocity, [-1.0, 2.0, -0.5])
    assert s.yaw == pytest.approx(-math.pi / 2)   # south in ENU
    assert s.yaw_rate == pytest.approx(-0.2)
