"""The conversions written once (sar_common.frames, sar_common.ros.state_msgs): state ->
odom / pose / tf and back through every reader (planner, controller, report), setpoint
frames, the nadir camera orientation, the capture message, and the parameter schemas of
sim_uav and the MAVLink bridge. Frames and signs: REP-103 (ENU, x east, y north, z up;
body x forward, y left) and REP-105 (pose in map, twist in <uav>/base_link)."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message

from coverage_tracker import sensing
from hedac_planner.planner_base import pose_state
from mavlink_bridge import frames as mav_frames
from mavlink_bridge.bridge_node import MavlinkBridge
from mpc_controller.messages import odometry_to_state
from sar_common import frames, names, presets
from sar_common import cdr
from sar_common.cdr import decode_odometry
from sar_common.parameters import parameter_fields
from sar_common.geodesy import GeoAnchor
from sar_common.grid import GridSpec
from sar_common.ros import state_msgs
from sar_common.ros.conversions import raster_to_msg, take_message, take_raster, take_terrain
from sar_common.ros.params import ParameterError
from sar_mission.mcap_data import _yaw as report_yaw
from sim_uav.sim_uav_node import SimUav
from log_testlib import RecordingLog

YAWS = [-math.pi + 1e-9, -2.0, -0.5, 0.0, 0.3, math.pi / 2, 2.9]
BASE = names.uav_frame("uav3", names.BASE_LINK)
SRC = Path(__file__).resolve().parents[2] / "src"


@pytest.mark.parametrize("yaw", YAWS)
def test_yaw_quaternion_round_trips_and_points_the_nose(yaw):
    q = frames.yaw_quaternion(yaw)
    assert frames.yaw_from_quaternion(*q) == pytest.approx(yaw, abs=1e-12)
    nose = frames.rotate(q, (1.0, 0.0, 0.0))           # body x forward, in ENU
    assert nose == pytest.approx((math.cos(yaw), math.sin(yaw), 0.0), abs=1e-12)


def test_body_velocity_signs_and_round_trip():
    # heading north (yaw pi/2): flying east is flying to the vehicle's right, body -y
    assert frames.map_to_body_velocity(1.0, 0.0, math.pi / 2) == pytest.approx((0.0, -1.0), abs=1e-12)
    assert frames.body_to_map_velocity(1.0, 0.0, math.pi / 2) == pytest.approx((0.0, 1.0), abs=1e-12)
    for yaw in YAWS:
        bx, by = frames.map_to_body_velocity(3.0, -4.0, yaw)
        assert frames.body_to_map_velocity(bx, by, yaw) == pytest.approx((3.0, -4.0), abs=1e-12)


def test_setpoint_frames():
    assert frames.setpoint_velocity_enu(names.MAP_FRAME, BASE, 1.0, 2.0, 1.0) == (1.0, 2.0)
    assert frames.setpoint_velocity_enu("", BASE, 1.0, 2.0, 1.0) == (1.0, 2.0)
    # forward in base_link while heading west is west in map
    assert frames.setpoint_velocity_enu(BASE, BASE, 2.0, 0.0, math.pi) == pytest.approx((-2.0, 0.0), abs=1e-12)
    with pytest.raises(frames.SetpointFrameError, match="'odom'.*expected 'map' or 'uav3/base_link'"):
        frames.setpoint_velocity_enu(names.ODOM_FRAME, BASE, 1.0, 0.0, 0.0)
    with pytest.raises(frames.SetpointFrameError):
        frames.setpoint_velocity_enu("uav4/base_link", BASE, 1.0, 0.0, 0.0)


@pytest.mark.parametrize("yaw", YAWS)
def test_one_nadir_camera_orientation(yaw):
    q = frames.camera_optical_orientation(yaw)
    # optical z (viewing direction) straight down; x (image width) to the body's right
    assert frames.rotate(q, (0.0, 0.0, 1.0)) == pytest.approx((0.0, 0.0, -1.0), abs=1e-12)
    assert frames.rotate(q, (1.0, 0.0, 0.0)) == pytest.approx((math.sin(yaw), -math.cos(yaw), 0.0), abs=1e-12)
    # image top (optical -y) towards the nose
    assert frames.rotate(q, (0.0, -1.0, 0.0)) == pytest.approx((math.cos(yaw), math.sin(yaw), 0.0), abs=1e-12)
    assert sensing.nadir_optical_quaternion(yaw) == q
    np.testing.assert_allclose(sensing.rotation_from_quaternion(q), sensing.nadir_optical_rotation(yaw), atol=1e-12)


def test_one_quaternion_to_matrix_is_scipys_rotation_and_refuses_zero_and_nan():
    from scipy.spatial.transform import Rotation  # the independent reference (the nodes no longer import it)

    rng = np.random.default_rng(3)
    for q in rng.normal(size=(500, 4)) * rng.uniform(0.01, 10.0, size=(500, 1)):  # not unit: normalised first
        np.testing.assert_allclose(frames.rotation_from_quaternion(q), Rotation.from_quat(q).as_matrix(), atol=1e-12)
    assert sensing.rotation_from_quaternion is frames.rotation_from_quaternion is mav_frames.rotation_from_quaternion
    for bad in ([0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1e-9], [math.nan, 0.0, 0.0, 1.0], [math.inf, 0.0, 0.0, 1.0]):
        with pytest.raises(ValueError, match="invalid orientation quaternion"):
            frames.rotation_from_quaternion(bad)


def test_time_conversions_are_exact():
    for ns in (0, 1, 999_999_999, 1_000_000_000, 123_456_789_012_345_678):
        stamp = state_msgs.ns_to_time(ns)
        assert 0 <= stamp.nanosec < 1_000_000_000
        assert state_msgs.time_to_ns(stamp) == ns


def _odometry(position, yaw, velocity, yaw_rate) -> state_msgs.StateMessages:
    msgs = state_msgs.StateMessages(BASE)
    msgs.update(state_msgs.ns_to_time(12_300_000_000), position,
                *frames.heading_body_twist(yaw, velocity, yaw_rate))
    return msgs


@pytest.mark.parametrize("yaw", YAWS)
def test_state_messages_round_trip_through_every_reader(yaw):
    position, velocity, yaw_rate = (10.0, -20.0, 55.5), (1.5, -2.5, 0.25), -0.1
    msgs = _odometry(position, yaw, velocity, yaw_rate)
    odom, pose, tf = msgs.odometry, msgs.pose, msgs.transform
    assert (odom.header.frame_id, odom.child_frame_id) == (names.MAP_FRAME, BASE)
    assert (tf.header.frame_id, tf.child_frame_id) == (names.MAP_FRAME, BASE)
    assert pose.header.frame_id == names.MAP_FRAME
    assert odom.header.stamp == pose.header.stamp == tf.header.stamp
    assert (odom.header.stamp.sec, odom.header.stamp.nanosec) == (12, 300_000_000)
    assert pose.pose == odom.pose.pose
    t = tf.transform
    assert (t.translation.x, t.translation.y, t.translation.z) == position
    assert t.rotation == odom.pose.pose.orientation
    # REP-105: the twist is in base_link, so its speed is the ENU speed and z is unchanged
    lin = odom.twist.twist.linear
    assert math.hypot(lin.x, lin.y) == pytest.approx(math.hypot(*velocity[:2]))
    assert lin.z == velocity[2] and odom.twist.twist.angular.z == yaw_rate
    # back: shared readers, the controller's, the planner's and the report's
    back_position, back_yaw = state_msgs.odometry_pose(odom)
    assert back_position == position and back_yaw == pytest.approx(yaw, abs=1e-12)
    assert state_msgs.odometry_velocity_enu(odom, back_yaw) == pytest.approx(velocity, abs=1e-12)
    state = odometry_to_state(odom)
    assert state.t == pytest.approx(12.3)
    np.testing.assert_allclose(state.position, position)
    np.testing.assert_allclose(state.velocity, velocity, atol=1e-12)
    assert state.yaw == back_yaw
    planned = pose_state(pose)  # the planner's epochs are poses
    assert (planned.x, planned.y, planned.yaw) == (position[0], position[1], back_yaw)
    # the same through the bytes on the wire: the readers subscribe raw (sar_common.cdr)
    wire = decode_odometry(serialize_message(odom))
    assert odometry_to_state(wire).t == state.t
    assert pose_state(cdr.decode(serialize_message(pose), cdr.POSE_STAMPED)) == planned
    np.testing.assert_array_equal(odometry_to_state(wire).velocity, state.velocity)
    assert report_yaw(odom.pose.pose.orientation) == back_yaw


def test_planner_refuses_a_non_finite_pose():
    msgs = _odometry((math.nan, 0.0, 0.0), 0.0, (0.0, 0.0, 0.0), 0.0)
    with pytest.raises(ValueError, match="non-finite"):
        pose_state(msgs.pose)


def test_bridge_odometry_twist_yaw_and_full_agree_when_level():
    yaw = 0.7
    state = mav_frames.EnuState(np.array([1.0, 2.0, 3.0]), np.array([2.0, 1.0, -0.5]), yaw, 0.2,
                                frames.yaw_quaternion(yaw), (0.0, 0.0, 0.2))
    q_yaw, lin_yaw, ang_yaw = mav_frames.odometry_twist(state, "yaw")
    q_full, lin_full, ang_full = mav_frames.odometry_twist(state, "full")
    assert q_yaw == pytest.approx(q_full) and ang_yaw == pytest.approx(ang_full)
    assert lin_yaw == pytest.approx(lin_full, abs=1e-12)
    assert frames.body_to_map_velocity(lin_yaw[0], lin_yaw[1], yaw) == pytest.approx((2.0, 1.0))


def test_camera_capture_message():
    camera = presets.camera_spec("zenmuse_x5s")
    q = frames.camera_optical_orientation(0.4)
    msg = state_msgs.camera_capture(state_msgs.ns_to_time(2_500_000_000), "uav3", 7, np.array([1.0, 2.0, 60.0]),
                                    q, camera)
    assert msg.header.frame_id == names.MAP_FRAME and msg.header.stamp.sec == 2
    assert (msg.uav_id, msg.sequence, msg.camera_model) == ("uav3", 7, camera.name)
    p = msg.camera_pose
    assert (p.position.x, p.position.y, p.position.z) == (1.0, 2.0, 60.0)
    assert (p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w) == q
    assert (msg.horizontal_fov, msg.vertical_fov) == (camera.horizontal_fov, camera.vertical_fov)
    assert (msg.image_width, msg.image_height) == (camera.image_width, camera.image_height)


def test_image_camera_info_poses_static_tf():
    stamp = state_msgs.ns_to_time(5)
    pixels = np.arange(2 * 3 * 3, dtype=np.uint8).reshape(2, 3, 3)
    img = state_msgs.rgb8_image(pixels, stamp, "uav3/camera_optical")
    assert (img.height, img.width, img.step, img.encoding) == (2, 3, 9, "rgb8")
    assert bytes(img.data) == pixels.tobytes()
    info = state_msgs.pinhole_camera_info(640, 480, (500.0, 501.0, 319.5, 239.5), stamp, "cam")
    assert list(info.k) == [500.0, 0.0, 319.5, 0.0, 501.0, 239.5, 0.0, 0.0, 1.0]
    assert info.p[0] == 500.0 and info.p[5] == 501.0 and (info.width, info.height) == (640, 480)
    poses = state_msgs.point_poses([(1.0, 2.0, 3.0), (4.0, 5.0, math.nan)], stamp)
    assert poses.header.frame_id == names.MAP_FRAME and len(poses.poses) == 2
    assert poses.poses[1].position.x == 4.0 and math.isnan(poses.poses[1].position.z)
    assert poses.poses[0].orientation.w == 1.0
    tf = state_msgs.static_transform(BASE, "uav3/camera_optical", frames.BODY_TO_CAMERA_OPTICAL)
    r = tf.transform.rotation
    assert (tf.header.frame_id, tf.child_frame_id) == (BASE, "uav3/camera_optical")
    assert (r.x, r.y, r.z, r.w) == frames.BODY_TO_CAMERA_OPTICAL


def _schema_names(node_class: type) -> list[str]:
    return [f.name for cls, prefix in node_class.parameter_schemas for f in parameter_fields(cls, prefix)]


@pytest.mark.parametrize("node_class, yaml_path, node_key", [
    (SimUav, SRC / "sim_uav" / "config" / "sim_uav.yaml", "sim_uav"),
    (MavlinkBridge, SRC / "mavlink_bridge" / "config" / "mavlink_bridge.yaml", "mavlink_bridge"),
])
def test_parameter_schemas_cover_the_package_yaml(node_class, yaml_path, node_key):
    declared = _schema_names(node_class)
    assert len(declared) == len(set(declared)), "a parameter declared twice"
    params = yaml.safe_load(yaml_path.read_text())[node_key]["ros__parameters"]
    assert set(params) - {"use_sim_time"} <= set(declared)


def test_sim_declares_its_schemas_with_ranges(context):
    node = SimUav(context=context, parameter_overrides=[Parameter("uav_ids", Parameter.Type.STRING_ARRAY,
                                                              ["uav0", "uav1"])])
    try:
        for name in _schema_names(SimUav):
            assert node.has_parameter(name), name
        assert node.get_parameter("dt").value == 0.1
        assert node.describe_parameter("dt").floating_point_range[0].from_value == 1e-3
        assert node.describe_parameter("start_yaw").floating_point_range[0].to_value == pytest.approx(math.pi)
        assert node.describe_parameter("seed").integer_range[0].from_value == 0
        assert [v.uav_id for v in node._world.vehicles] == ["uav0", "uav1"]
        assert node._world.dt_ns == 100_000_000
    finally:
        node.close()
    with pytest.raises(ParameterError, match="dt"):
        SimUav(context=context, parameter_overrides=[Parameter("dt", Parameter.Type.DOUBLE, 2.0)])


def test_take_terrain_hands_over_or_refuses():
    grid = GridSpec(-10.0, -20.0, 5.0, 4, 3)
    values = np.arange(12, dtype=np.float32).reshape(grid.shape)
    msg = raster_to_msg(grid, values, "elevation", "m", GeoAnchor(47.0, 8.0, 400.0), revision=3)
    got, log = [], RecordingLog()
    assert take_terrain(msg, lambda g, v: got.append((g, v)), log) == grid
    assert got[0][0] == grid and np.array_equal(got[0][1], values)
    assert log.lines == [("info", "terrain 4 x 3 cells at 5.0 m (revision 3)")]
    msg.width = 5  # 12 values for a 5 x 3 grid

    def never(g, v):
        raise AssertionError("a malformed raster was handed over")

    assert take_terrain(msg, never, log) is None
    assert log.lines[-1][0] == "error" and "ignoring malformed terrain" in log.lines[-1][1]

    def refuse(g, v):
        raise ValueError("terrain without a single finite cell")

    msg.width = 4
    assert take_terrain(msg, refuse, log) is None
    assert log.lines[-1] == ("error", "ignoring malformed terrain: terrain without a single finite cell")


def test_take_message_decodes_or_logs_and_gives_none():
    from geometry_msgs.msg import TwistStamped

    msg = TwistStamped()
    msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id = 12, 300_000_000, "map"
    msg.twist.linear.x, msg.twist.angular.z = 2.5, -0.25
    data, log = serialize_message(msg), RecordingLog()
    got = take_message(data, "geometry_msgs/msg/TwistStamped", log, "uav0: ignoring setpoint")
    assert (got.header.stamp.sec, got.header.stamp.nanosec, got.header.frame_id) == (12, 300_000_000, "map")
    assert (got.twist.linear.x, got.twist.angular.z) == (2.5, -0.25) and log.lines == []
    # the stamp back as a publishable builtin_interfaces/Time, exact
    assert state_msgs.time_msg(got.header.stamp) == msg.header.stamp
    assert take_message(data[:-9], "geometry_msgs/msg/TwistStamped", log, "uav0: ignoring setpoint") is None
    assert log.lines[-1][0] == "error"
    assert log.lines[-1][1].startswith(f"uav0: ignoring setpoint: {len(data) - 9} bytes are no geometry_msgs/msg/TwistStamped")


def test_take_raster_hands_over_grid_values_and_anchor_or_refuses():
    grid = GridSpec(0.0, 0.0, 10.0, 2, 2)
    values = np.array([[0.1, 0.2], [0.3, 0.4]], dtype=np.float32)
    anchor = GeoAnchor(45.2, 14.2, 12.0)
    msg = raster_to_msg(grid, values, "prior", "1/m^2", anchor)
    got, log = [], RecordingLog()
    assert take_raster(msg, lambda g, v, a: got.append((g, v, a)), log, "prior") == grid
    assert got[0][0] == grid and np.array_equal(got[0][1], values) and got[0][2] == anchor
    assert log.lines == []
    msg.anchor.latitude = float("nan")  # an anchor no ENU frame can be built on

    def never(g, v, a):
        raise AssertionError("a raster with an unusable anchor was handed over")

    assert take_raster(msg, never, log, "prior") is None
    assert log.lines[-1][0] == "error" and log.lines[-1][1].startswith("ignoring malformed prior: anchor latitude")


def test_an_anchor_of_integer_degrees_serializes():
    """An anchor made of ints (or numpy scalars) holds floats, so the message it becomes
    serializes (a float64 field given an int aborts rclpy's serializer)."""
    from sar_common.ros.conversions import anchor_from_msg, anchor_to_msg

    anchor = GeoAnchor(45, 14, np.int64(500))
    assert all(type(v) is float for v in (anchor.latitude, anchor.longitude, anchor.altitude))
    msg = anchor_to_msg(anchor)
    back = anchor_from_msg(take_message(serialize_message(msg), "sar_interfaces/msg/GeoAnchor", None, "anchor"))
    assert back == GeoAnchor(45.0, 14.0, 500.0)
