"""viz_node in its own process over DDS: inputs published here, its standard messages read back."""
from __future__ import annotations

import os
import subprocess
import threading
from pathlib import Path

import numpy as np
import pytest

from ros_testlib import RosSession
from sar_common import names
from sar_common.geodesy import GeoAnchor
from sar_common.grid import GridSpec
from wait_testlib import wait_until

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[2]
EXECUTABLE = REPO / "ros2_ws" / "install" / "sar_live_view" / "lib" / "sar_live_view" / "viz_node"


@pytest.fixture()
def graph(ros_domain, tmp_path):
    """(the test's node, a reader of the viz node's log so far)."""
    env = {**os.environ, "ROS_DOMAIN_ID": str(ros_domain)}
    log_path = tmp_path / "viz_node.log"
    with open(log_path, "w") as log:
        process = subprocess.Popen([str(EXECUTABLE), "--ros-args", "-p", "uav_ids:=[uav0]", "-p", "rate_hz:=5.0",
                                    "-p", "fix_period:=0.0"], env=env, stdout=log, stderr=subprocess.STDOUT)
    session = RosSession(ros_domain, "viz_test")
    node = session.node
    stop = threading.Event()

    def spin():  # the test waits on its own thread (wait_until), the executor spins here
        while not stop.is_set():
            session.executor.spin_once(timeout_sec=0.05)

    thread = threading.Thread(target=spin, daemon=True)
    thread.start()
    yield node, log_path.read_text
    stop.set()
    thread.join(timeout=5)
    process.terminate()
    process.wait(timeout=30)
    session.close()
    assert process.returncode == 0, log_path.read_text()


def test_viz_node_converts_fields_area_detections_and_pose(graph):
    from geometry_msgs.msg import Point32, Polygon, PoseStamped
    from nav_msgs.msg import OccupancyGrid, Path
    from sar_interfaces.msg import Detection, DetectionArray, SearchArea, SearchZone
    from sensor_msgs.msg import NavSatFix
    from visualization_msgs.msg import MarkerArray

    from sar_common.ros import qos
    from sar_common.ros.conversions import anchor_to_msg, raster_to_msg

    node, log = graph
    got: dict[str, list] = {}

    def keep(topic):
        return lambda msg: got.setdefault(topic, []).append(msg)

    for topic, kind, profile in [(names.UNDETECTED_GRID, OccupancyGrid, qos.LATEST),
                                 (names.TERRAIN_GRID, OccupancyGrid, qos.LATCHED),
                                 (names.AREA_MARKERS, MarkerArray, qos.LATCHED),
                                 (names.DETECTION_MARKERS, MarkerArray, qos.LATEST),
                                 (names.ROUTE_MARKERS, MarkerArray, qos.LATEST),
                                 (names.uav_topic("uav0", names.GNSS_FIX), NavSatFix, qos.RELIABLE)]:
        node.create_subscription(kind, topic, keep(topic), profile)
    anchor = GeoAnchor(45.0, 14.0, 500.0)
    grid = GridSpec(-10.0, -20.0, 5.0, 4, 3)
    pub = {
        "terrain": node.create_publisher(type(raster_to_msg(grid, np.zeros(grid.shape), "e", "m", anchor)),
                                         names.TERRAIN_ELEVATION, qos.LATCHED),
        "area": node.create_publisher(SearchArea, names.SEARCH_AREA, qos.LATCHED),
        "m": node.create_publisher(type(raster_to_msg(grid, np.zeros(grid.shape), "m", "1", anchor)),
                                   names.UNDETECTED_DENSITY, qos.LATEST),
        "det": node.create_publisher(DetectionArray, names.uav_topic("uav0", names.DETECTIONS), qos.RELIABLE),
        "pose": node.create_publisher(PoseStamped, names.uav_topic("uav0", names.POSE), qos.RELIABLE),
        "route": node.create_publisher(Path, names.uav_topic("uav0", names.REFERENCE_ROUTE), qos.LATEST),
    }
    assert wait_until(lambda: all(p.get_subscription_count() > 0 for p in pub.values()), 60.0), "viz_node not up"
    elevation = np.arange(12, dtype=float).reshape(grid.shape) + 100.0
    pub["terrain"].publish(raster_to_msg(grid, elevation, "elevation", "m", anchor))
    area = SearchArea()
    area.anchor = anchor_to_msg(anchor)
    square = Polygon(points=[Point32(x=float(x), y=float(y), z=0.0) for x, y in [(0, 0), (100, 0), (100, 100), (0, 100)]])
    area.flight_area = square
    area.zones = [SearchZone(name="A", polygon=square, people=2.0)]
    pub["area"].publish(area)
    pub["m"].publish(b"\x00\x01\x00\x00garbage")  # no RasterField: logged when due, and the node goes on
    assert wait_until(lambda: "ignoring a malformed /search/undetected" in log(), 30.0), log()
    m0 = np.full(grid.shape, 4.0)
    m0[0, 0] = np.nan
    pub["m"].publish(raster_to_msg(grid, m0, "undetected", "1", anchor))
    assert wait_until(lambda: names.UNDETECTED_GRID in got, 30.0)
    m1 = m0 / 2
    m1[2, 3] = 4.0
    pub["m"].publish(raster_to_msg(grid, m1, "undetected", "1", anchor, revision=1))
    detections = DetectionArray(uav_id="uav0")
    detections.detections = [Detection(ground_valid=True), Detection(ground_valid=False)]
    detections.detections[0].ground_position.x, detections.detections[0].ground_position.y = 30.0, 40.0
    pub["det"].publish(detections)
    pub["pose"].publish(b"\x00\x01\x00\x00garbage")  # no PoseStamped: logged, and the node goes on
    pose = PoseStamped()
    pose.header.stamp.sec = 3
    pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = 100.0, 200.0, 55.0
    pub["pose"].publish(pose)
    assert wait_until(lambda: len(got.get(names.UNDETECTED_GRID, [])) >= 2 and names.DETECTION_MARKERS in got
                      and names.uav_topic("uav0", names.GNSS_FIX) in got and names.TERRAIN_GRID in got
                      and names.AREA_MARKERS in got, 30.0), sorted(got)

    first, second = got[names.UNDETECTED_GRID][0], got[names.UNDETECTED_GRID][-1]
    assert (first.info.width, first.info.height, first.info.resolution) == (4, 3, 5.0)
    assert (first.info.origin.position.x, first.info.origin.position.y) == (-10.0, -20.0)
    assert first.header.frame_id == names.MAP_FRAME
    cells = np.asarray(second.data, dtype=np.int8).reshape(3, 4)
    # m against the first m's maximum (4): halved cells at 50, the untouched one at 100, NaN unknown
    assert cells[0, 0] == -1 and cells[2, 3] == 100 and cells[1, 1] == 50
    terrain = np.asarray(got[names.TERRAIN_GRID][-1].data, dtype=np.int8).reshape(3, 4)
    assert terrain[0, 0] == 0 and terrain[2, 3] == 100
    markers = got[names.AREA_MARKERS][-1].markers
    assert [m.ns for m in markers] == ["flight_area", "zones", "zone_labels"]
    assert len(markers[0].points) == 5 and markers[2].text == "A (2)"
    assert (markers[2].pose.position.x, markers[2].pose.position.y) == pytest.approx((50.0, 50.0))
    dets = got[names.DETECTION_MARKERS][-1].markers
    assert len(dets) == 1 and [(p.x, p.y) for p in dets[0].points] == [(30.0, 40.0)]  # the invalid one left out
    fix = got[names.uav_topic("uav0", names.GNSS_FIX)][-1]
    lat, lon, alt = anchor.to_geodetic(100.0, 200.0, 55.0)
    assert (fix.latitude, fix.longitude, fix.altitude) == pytest.approx((float(lat), float(lon), float(alt)))
    assert fix.header.stamp.sec == 3 and fix.header.frame_id == "uav0/base_link"
    # the planner's route as a line strip of its points (read raw); bytes that are no Path are skipped
    pub["route"].publish(b"\x00\x01\x00\x00no path")
    route = Path()
    for x, y in [(100.0, 200.0), (110.0, 205.0), (120.0, 215.0)]:
        point = PoseStamped()
        point.pose.position.x, point.pose.position.y = x, y
        route.poses.append(point)
    pub["route"].publish(route)

    def route_points():
        for markers in got.get(names.ROUTE_MARKERS, []):
            for marker in markers.markers:
                if marker.ns == "routes":
                    return [(q.x, q.y) for q in marker.points]
        return None

    assert wait_until(lambda: route_points() is not None, 30.0)
    assert route_points() == [(100.0, 200.0), (110.0, 205.0), (120.0, 215.0)]
    # markers made after a pose carry its stamp: the node reads no clock (no use_sim_time here)
    pub["det"].publish(detections)
    assert wait_until(lambda: got[names.DETECTION_MARKERS][-1].markers[0].header.stamp.sec == 3, 30.0)
