"""``viz_node``: the project's fields, area, routes and detections as standard viewer messages.

Foxglove's 3D and Map panels and RViz draw these without extensions; the project's own
topics are left as they are. Grids (``nav_msgs/OccupancyGrid``, scaled as
:mod:`sar_live_view.viz` says) and route/detection markers are published at most
``rate_hz`` times per wall second, each only when its input changed; the terrain grid and
the area markers are latched; each UAV's ``fix`` (``sensor_msgs/NavSatFix``) follows its
pose, at most once per ``fix_period`` simulated seconds. The node reads no clock (run it
with ``use_sim_time: false``): markers carry the latest pose's stamp.
"""
from __future__ import annotations

import array
import sys
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point, PoseStamped
from nav_msgs.msg import OccupancyGrid, Path
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from sar_interfaces.msg import DetectionArray, RasterField, SearchArea
from sensor_msgs.msg import NavSatFix, NavSatStatus
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from sar_common import names
from sar_common import cdr
from sar_common.ros import qos, state_msgs
from sar_common.ros.conversions import anchor_from_msg, polygon_from_msg, take_message, time_to_seconds
from sar_common.ros.node_main import run_node
from sar_common.ros.params import declare_dataclass
from sar_live_view.node_config import VizConfig
from sar_live_view.viz import (
    closed_ring,
    detection_probability,
    finite_range,
    occupancy_values,
    polygon_centroid,
    uav_colour,
)

NODE_NAME = "viz_node"
TRAJECTORY_POINTS_MAX = 5000  # per UAV: older points are thinned out


def _colour(rgba: tuple[float, float, float, float]) -> ColorRGBA:
    return ColorRGBA(r=float(rgba[0]), g=float(rgba[1]), b=float(rgba[2]), a=float(rgba[3]))


class VizNode(Node):
    """Subscribes to the search's own topics and republishes them for standard panels."""

    # The (config dataclass, prefix) pairs whose fields are this node's parameters.
    parameter_schemas: tuple[tuple[type, str], ...] = ((VizConfig, ""),)

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        c: VizConfig = declare_dataclass(self, VizConfig)
        self._uav_ids = list(c.uav_ids)
        rate = c.rate_hz
        self._fix_period = c.fix_period
        self._marker_height = c.marker_height
        self._trajectory_period = c.trajectory_period
        self._anchor = None
        self._fields: dict[str, bytes] = {}  # the latest of each field, serialized
        self._dirty: set[str] = set()
        self._m_high = 0.0  # running maximum of m: m only falls, so the first one sets the scale
        self._routes: dict[str, np.ndarray] = {}  # (N, 3) route points per UAV
        self._trajectories: dict[str, list[Point]] = {u: [] for u in self._uav_ids}
        self._last_traj: dict[str, float] = {}
        self._last_fix: dict[str, float] = {}
        self._detections: dict[str, list[Point]] = {u: [] for u in self._uav_ids}
        self._markers_dirty = False
        self._detections_dirty = False
        # Markers carry the latest pose's stamp (time 0, "the latest transform", before the
        # first): the node reads no clock, so it need not take the /clock of every step.
        self._latest_stamp = Time()

        self._grid_pubs = {
            names.UNDETECTED_DENSITY: self.create_publisher(OccupancyGrid, names.UNDETECTED_GRID, qos.LATEST),
            names.POTENTIAL: self.create_publisher(OccupancyGrid, names.POTENTIAL_GRID, qos.LATEST),
            names.COVERAGE: self.create_publisher(OccupancyGrid, names.COVERAGE_GRID, qos.LATEST),
        }
        self._terrain_pub = self.create_publisher(OccupancyGrid, names.TERRAIN_GRID, qos.LATCHED)
        self._area_pub = self.create_publisher(MarkerArray, names.AREA_MARKERS, qos.LATCHED)
        self._route_pub = self.create_publisher(MarkerArray, names.ROUTE_MARKERS, qos.LATEST)
        self._detection_pub = self.create_publisher(MarkerArray, names.DETECTION_MARKERS, qos.LATEST)
        self._fix_pubs = {u: self.create_publisher(NavSatFix, names.uav_topic(u, names.GNSS_FIX), qos.RELIABLE)
                          for u in self._uav_ids}

        self.create_subscription(RasterField, names.TERRAIN_ELEVATION, self._on_terrain, qos.LATCHED)
        self.create_subscription(SearchArea, names.SEARCH_AREA, self._on_area, qos.LATCHED)
        for topic in self._grid_pubs:
            # raw: a field (650 kB for m) comes with every capture, many per wall second, and
            # rclpy's conversion costs ms; only the latest is decoded, when the timer publishes
            self.create_subscription(RasterField, topic, lambda data, t=topic: self._on_field(t, data), qos.LATEST,
                                     raw=True)
        for uav_id in self._uav_ids:
            # the pose, not the odometry: a viewer's topic (the simulator sends it every
            # pose_period, not every step), and no fix or trajectory point needs more
            self.create_subscription(PoseStamped, names.uav_topic(uav_id, names.POSE),  # raw: sar_common.cdr
                                     lambda data, u=uav_id: self._on_pose(u, data), qos.RELIABLE, raw=True)
            self.create_subscription(Path, names.uav_topic(uav_id, names.REFERENCE_ROUTE),  # raw: sar_common.cdr
                                     lambda data, u=uav_id: self._on_route(u, data), qos.LATEST, raw=True)
            self.create_subscription(DetectionArray, names.uav_topic(uav_id, names.DETECTIONS),
                                     lambda msg, u=uav_id: self._on_detections(u, msg), qos.RELIABLE)
        self._wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(1.0 / rate, self._publish, clock=self._wall)
        self.get_logger().info(f"visualisation topics for {self._uav_ids} at up to {rate:g} Hz")

    # --- inputs -------------------------------------------------------------------
    def _on_terrain(self, msg: RasterField) -> None:
        values = np.frombuffer(msg.data, dtype=np.float32)
        low, high = finite_range(values)
        self._terrain_pub.publish(self._grid(msg, occupancy_values(values, low, high)))

    def _on_area(self, msg: SearchArea) -> None:
        try:
            self._anchor = anchor_from_msg(msg.anchor)
        except ValueError as exc:
            self.get_logger().error(f"search area with an unusable anchor ({exc}): no NavSatFix")
        self._area_pub.publish(self._area_markers(msg))

    def _on_field(self, topic: str, data: bytes) -> None:
        self._fields[topic] = data
        self._dirty.add(topic)

    def _on_route(self, uav_id: str, data: bytes) -> None:
        try:
            self._routes[uav_id] = cdr.decode_path_poses(data)[1][:, :3]
        except cdr.CdrDecodeError as exc:
            self.get_logger().error(f"{uav_id}: ignoring route: {exc}", throttle_duration_sec=5.0)
            return
        self._markers_dirty = True

    def _on_detections(self, uav_id: str, msg: DetectionArray) -> None:
        points = [d.ground_position for d in msg.detections if d.ground_valid]
        if points:
            self._detections[uav_id].extend(points)
            self._detections_dirty = True

    def _on_pose(self, uav_id: str, data: bytes) -> None:
        msg = take_message(data, cdr.POSE_STAMPED, self.get_logger(), f"{uav_id}: ignoring pose")
        if msg is None:
            return
        t = time_to_seconds(msg.header.stamp)
        if t > time_to_seconds(self._latest_stamp):
            self._latest_stamp = state_msgs.time_msg(msg.header.stamp)
        p = msg.pose.position
        if t - self._last_traj.get(uav_id, -np.inf) >= self._trajectory_period:
            self._last_traj[uav_id] = t
            trajectory = self._trajectories[uav_id]
            trajectory.append(Point(x=p.x, y=p.y, z=p.z))
            if len(trajectory) > TRAJECTORY_POINTS_MAX:
                del trajectory[::2]
            self._markers_dirty = True
        if self._anchor is None or t - self._last_fix.get(uav_id, -np.inf) < self._fix_period:
            return
        self._last_fix[uav_id] = t
        lat, lon, alt = self._anchor.to_geodetic(p.x, p.y, p.z)
        fix = NavSatFix()
        fix.header.stamp = state_msgs.time_msg(msg.header.stamp)
        fix.header.frame_id = names.uav_frame(uav_id, names.BASE_LINK)
        fix.status.status = NavSatStatus.STATUS_FIX
        fix.status.service = NavSatStatus.SERVICE_GPS
        fix.latitude, fix.longitude, fix.altitude = float(lat), float(lon), float(alt)
        fix.position_covariance_type = NavSatFix.COVARIANCE_TYPE_UNKNOWN
        self._fix_pubs[uav_id].publish(fix)

    # --- outputs ------------------------------------------------------------------
    def _grid(self, field: RasterField, cells: np.ndarray) -> OccupancyGrid:
        grid = OccupancyGrid()
        grid.header = field.header
        grid.header.frame_id = field.header.frame_id or names.MAP_FRAME
        grid.info.map_load_time = field.header.stamp
        grid.info.resolution = float(field.resolution)
        grid.info.width, grid.info.height = int(field.width), int(field.height)
        grid.info.origin.position.x, grid.info.origin.position.y = float(field.origin.x), float(field.origin.y)
        grid.info.origin.orientation.w = 1.0
        grid.data = array.array("b", cells.tobytes())  # int8[]: a buffer copy, not a list
        return grid

    def _publish(self) -> None:
        for topic in sorted(self._dirty):
            try:
                field = deserialize_message(self._fields[topic], RasterField)
            except RuntimeError as exc:  # rclpy's RMWError: bytes that are no RasterField
                self.get_logger().error(f"ignoring a malformed {topic}: {exc}", throttle_duration_sec=10.0)
                continue
            values = np.frombuffer(field.data, dtype=np.float32)
            if topic == names.UNDETECTED_DENSITY:
                self._m_high = max(self._m_high, finite_range(values)[1])
                cells = occupancy_values(values, 0.0, self._m_high)
            elif topic == names.COVERAGE:
                cells = occupancy_values(detection_probability(values), 0.0, 1.0)
            else:
                cells = occupancy_values(values, *finite_range(values))
            self._grid_pubs[topic].publish(self._grid(field, cells))
        self._dirty.clear()
        if self._markers_dirty:
            self._markers_dirty = False
            markers = self._route_markers()
            if markers.markers:  # nothing to draw yet (one trajectory point, no route)
                self._route_pub.publish(markers)
        if self._detections_dirty:
            self._detections_dirty = False
            self._detection_pub.publish(self._detection_markers())

    def _marker(self, ns: str, marker_id: int, kind: int, rgba: tuple, width: float) -> Marker:
        marker = Marker()
        marker.header.frame_id = names.MAP_FRAME
        marker.header.stamp = self._latest_stamp
        marker.ns, marker.id, marker.type, marker.action = ns, marker_id, kind, Marker.ADD
        marker.pose.orientation.w = 1.0
        marker.scale.x = marker.scale.y = marker.scale.z = float(width)
        marker.color = _colour(rgba)
        marker.frame_locked = True
        return marker

    def _outline(self, ns: str, marker_id: int, vertices: np.ndarray, rgba: tuple, width: float) -> Marker:
        marker = self._marker(ns, marker_id, Marker.LINE_STRIP, rgba, width)
        marker.points = [Point(x=float(x), y=float(y), z=float(self._marker_height)) for x, y in closed_ring(vertices)]
        return marker

    def _area_markers(self, msg: SearchArea) -> MarkerArray:
        out = MarkerArray()
        out.markers.append(self._outline("flight_area", 0, polygon_from_msg(msg.flight_area), (1, 1, 1, 1), 4.0))
        for i, zone in enumerate(msg.no_fly_zones):
            out.markers.append(self._outline("no_fly_zones", i, polygon_from_msg(zone), (0.9, 0.1, 0.1, 1), 4.0))
        for i, zone in enumerate(msg.zones):
            vertices = polygon_from_msg(zone.polygon)
            out.markers.append(self._outline("zones", i, vertices, (1.0, 0.85, 0.1, 1), 3.0))
            label = self._marker("zone_labels", i, Marker.TEXT_VIEW_FACING, (1.0, 0.85, 0.1, 1), 40.0)
            label.pose.position.x, label.pose.position.y = polygon_centroid(vertices)
            label.pose.position.z = float(self._marker_height)
            label.text = f"{zone.name} ({zone.people:g})"
            out.markers.append(label)
        return out

    def _route_markers(self) -> MarkerArray:
        out = MarkerArray()
        for index, uav_id in enumerate(self._uav_ids):
            if uav_id in self._routes:
                route = self._marker("routes", index, Marker.LINE_STRIP, uav_colour(index), 3.0)
                route.points = [Point(x=x, y=y, z=z) for x, y, z in self._routes[uav_id].tolist()]
                out.markers.append(route)
            if len(self._trajectories[uav_id]) >= 2:
                rgba = uav_colour(index)
                trajectory = self._marker("trajectories", index, Marker.LINE_STRIP, (*rgba[:3], 0.6), 2.0)
                trajectory.points = list(self._trajectories[uav_id])
                out.markers.append(trajectory)
        return out

    def _detection_markers(self) -> MarkerArray:
        out = MarkerArray()
        for index, uav_id in enumerate(self._uav_ids):
            if self._detections[uav_id]:
                marker = self._marker("detections", index, Marker.SPHERE_LIST, uav_colour(index), 8.0)
                marker.points = list(self._detections[uav_id])
                out.markers.append(marker)
        return out


def main(args: list[str] | None = None) -> int:
    return run_node(VizNode, NODE_NAME, args)


if __name__ == "__main__":
    sys.exit(main())
