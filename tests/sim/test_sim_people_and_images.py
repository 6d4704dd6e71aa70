"""People placement (pure) and sim_uav's camera images over DDS.

The node tests run sim_uav as a separate process against the echo controller of
sim_uav.echo_peer, each on its own ROS_DOMAIN_ID (new_ros_context), and kill the process they start.
"""
from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pytest
import shapely
from geometry_msgs.msg import Point32, PoseArray
from rclpy.context import Context
from sar_interfaces.msg import SearchArea, SearchZone
from sensor_msgs.msg import CameraInfo, Image

from sim_uav.echo_peer import EchoPeer, start_sim, stamp_ns, stop

from sar_common import names
from sar_common.presets import camera_spec
from sar_common.ros import qos
from sim_uav import people as people_model
from sim_uav.fast_wait import SubscriptionWaiter

GROUND = 100.0
SQUARE = np.array([[0.0, 0.0], [40.0, 0.0], [40.0, 40.0], [0.0, 40.0]])
TEST_ZONES = [
    people_model.ZoneSpec("A", SQUARE + [-200.0, -200.0], 25.0),
    people_model.ZoneSpec("B", np.array([[50.0, -50.0], [150.0, -60.0], [100.0, 30.0]]), 27.0),  # a triangle
    people_model.ZoneSpec("C", SQUARE * [2.0, 0.5] + [0.0, 100.0], 26.0),
]


# --------------------------------------------------------------------------- pure placement
def _default_zones() -> list[people_model.ZoneSpec]:
    from terrain_server.scenario import default_scenario_path, load_scenario

    return [people_model.ZoneSpec(z.name, z.polygon, z.people) for z in load_scenario(default_scenario_path()).zones]


def test_counts_follow_table5_and_add_up():
    assert people_model.zone_counts([25, 27, 26], 78) == [25, 27, 26]
    assert people_model.zone_counts([25, 27, 26], 39) == [13, 13, 13]  # 12.5, 13.5, 13 -> remainders
    for total in (0, 1, 7, 78, 1000):
        counts = people_model.zone_counts([25, 27, 26], total)
        assert sum(counts) == total and all(abs(c - total * w / 78) < 1 for c, w in zip(counts, (25, 27, 26)))
    with pytest.raises(ValueError, match=">= 0"):
        people_model.zone_counts([1, 2], -1)
    with pytest.raises(ValueError, match="finite"):
        people_model.zone_counts([1, math.nan], 3)
    with pytest.raises(ValueError, match="zero expected"):
        people_model.zone_counts([0, 0], 3)
    with pytest.raises(ValueError, match="no zones"):
        people_model.zone_counts([], 3)


def test_default_scenario_people_inside_their_zones():
    zones = _default_zones()
    assert [z.name for z in zones] == ["A", "B", "C"]
    placed = people_model.place_people(zones, seed=3)
    assert len(placed) == 78 + 2
    by_zone = {z.name: [p for p in placed if p.zone == z.name] for z in zones}
    assert [len(by_zone[n]) for n in "ABC"] == [25, 27, 26]
    for z in zones:
        poly = shapely.Polygon(z.polygon)
        pts = people_model.positions(by_zone[z.name])
        assert shapely.contains_xy(poly, pts[:, 0], pts[:, 1]).all()
    operators = [p for p in placed if p.zone == "home"]
    assert len(operators) == 2
    for p in operators:
        assert math.hypot(p.x, p.y) == pytest.approx(people_model.OPERATOR_RADIUS)
        assert p.pose == "standing" and p.walk_amplitude == 0.0


def test_uniform_spread_and_determinism():
    zones = TEST_ZONES
    a = people_model.place_people(zones, total=3000, operators=0, seed=5)
    b = people_model.place_people(zones, total=3000, operators=0, seed=5)
    c = people_model.place_people(zones, total=3000, operators=0, seed=6)
    assert a == b
    assert a != c
    # uniform: each quadrant of zone A (a square) holds about a quarter of its people
    pa = people_model.positions([p for p in a if p.zone == "A"])
    centre = SQUARE.mean(axis=0) + [-200.0, -200.0]
    quadrants = np.bincount(2 * (pa[:, 0] > centre[0]) + (pa[:, 1] > centre[1]), minlength=4)
    assert len(pa) == round(3000 * 25 / 78) and np.all(np.abs(quadrants / len(pa) - 0.25) < 0.05), quadrants
    # each zone draws from its own stream: another zone's weight does not move its first people
    fewer = people_model.place_people([zones[0], zones[1], people_model.ZoneSpec("C", zones[2].polygon, 1.0)],
                                      total=3000, operators=0, seed=5)
    pa2 = people_model.positions([p for p in fewer if p.zone == "A"])
    assert len(pa2) > len(pa)
    np.testing.assert_array_equal(pa2[:100], pa[:100])


def test_walking_is_slow_and_bounded():
    placed = people_model.place_people(TEST_ZONES, total=60, operators=2, seed=1, walk_speed=0.5)
    assert people_model.any_walking(placed)
    t = np.arange(0.0, 1200.0, 1.0)
    tracks = np.stack([people_model.positions(placed, ti) for ti in t])  # (T, n, 2)
    speeds = np.linalg.norm(np.diff(tracks, axis=0), axis=2)               # m per 1 s
    assert speeds.max() <= 0.5 + 1e-9 and speeds.max() > 0.1
    assert np.all(speeds[:, -2:] == 0.0)                                  # operators stand still
    still = people_model.place_people(TEST_ZONES, total=60, operators=2, seed=1)
    assert not people_model.any_walking(still)
    with pytest.raises(ValueError, match="walk_speed"):
        people_model.place_people(TEST_ZONES, walk_speed=10.0)
    with pytest.raises(ValueError, match="degenerate"):
        people_model.place_people([people_model.ZoneSpec("flat", np.array([[0, 0], [1, 1], [2, 2]]), 1.0)], total=2)
    with pytest.raises(ValueError, match="3 finite"):
        people_model.place_people([people_model.ZoneSpec("nan", np.array([[0, 0], [1, np.nan], [2, 0]]), 1.0)])


# --------------------------------------------------------------------------- the node over DDS
class Recorder(EchoPeer):
    """The echo peer, plus a SearchArea publisher and an image/info/ground-truth recorder that
    notes the publish time (source timestamp) of each image, info and capture."""

    def __init__(self, uav_ids, zones, **kwargs) -> None:
        super().__init__(uav_ids, ground=GROUND, **kwargs)
        self.published: dict[tuple[str, int], int] = {}  # (kind, header stamp) -> source timestamp
        self.images: list[Image] = []
        self.infos: list[CameraInfo] = []
        self.truth: list[PoseArray] = []
        self.area_pub = self.create_publisher(SearchArea, names.SEARCH_AREA, qos.LATCHED)
        area = SearchArea()
        area.header.frame_id = names.MAP_FRAME
        for z in zones:
            msg = SearchZone(name=z.name, people=float(z.people))
            msg.polygon.points = [Point32(x=float(x), y=float(y)) for x, y in z.polygon]
            area.zones.append(msg)
        self.area_pub.publish(area)
        subs = list(self.waiter._subs)
        for sub in subs:
            if sub.topic_name == names.uav_topic("uav0", names.CAMERA_CAPTURE):
                sub.callback = self._noting("capture", sub.callback)
        subs += [
            self.create_subscription(Image, names.uav_topic("uav0", names.CAMERA_IMAGE),
                                     self._noting("image", self.images.append), qos.RELIABLE),
            self.create_subscription(CameraInfo, names.uav_topic("uav0", names.CAMERA_INFO),
                                     self._noting("info", self.infos.append), qos.RELIABLE),
            self.create_subscription(PoseArray, names.PEOPLE_GROUND_TRUTH, self.truth.append, qos.LATCHED),
        ]
        self.waiter.close()
        self.waiter = SubscriptionWaiter(self, subs)

    def _noting(self, kind: str, inner):
        def callback(msg):
            self.published[(kind, stamp_ns(msg.header.stamp))] = int(self.waiter.last_info["source_timestamp"])
            inner(msg)
        return callback


def _run(ctx: Context, domain: int, params: dict, tmp_path: Path, zones, wall_limit: float = 60.0, **peer_kwargs):
    log_path = tmp_path / f"sim_{domain}.log"
    proc = start_sim(params, domain, log_path)
    peer = Recorder(["uav0"], zones, context=ctx, **peer_kwargs)
    try:
        finished = peer.spin_until(lambda: proc.poll() is not None, wall_limit)
        end = time.monotonic() + 0.5
        while time.monotonic() < end:
            peer.waiter.spin_once(0.05)
    finally:
        stop(proc)
        log = log_path.read_text()
        peer.close()
    assert finished, f"sim did not finish within {wall_limit} s:\n{log[-3000:]}"
    assert proc.returncode == 0, log[-3000:]
    return peer, log


@pytest.mark.timeout(120)
def test_images_and_info_before_each_capture(tmp_path, new_ros_context):
    params = {"uav_ids": ["uav0"], "max_sim_time": 6.5, "wait_for_coverage_ack": False, "capture_interval": [2.0],
              "publish_images": True, "image_downscale": 16.0, "people_total": 40, "people_seed": 2}
    peer, log = _run(*new_ros_context(), params, tmp_path, TEST_ZONES)
    caps = peer.captures["uav0"]
    assert [stamp_ns(c.header.stamp) for c in caps] == [2 * 10**9, 4 * 10**9, 6 * 10**9]
    assert [stamp_ns(i.header.stamp) for i in peer.images] == [stamp_ns(c.header.stamp) for c in caps]
    assert [stamp_ns(i.header.stamp) for i in peer.infos] == [stamp_ns(c.header.stamp) for c in caps]
    # publish order (writer source timestamps): image, info, then the capture with the same stamp
    published = peer.published
    for c in caps:
        t = stamp_ns(c.header.stamp)
        assert 0 < published[("image", t)] <= published[("info", t)] <= published[("capture", t)]
    spec = camera_spec("zenmuse_x5s")
    for img, info, cap in zip(peer.images, peer.infos, caps):
        assert (img.width, img.height, img.encoding, img.step) == (330, 186, "rgb8", 990)
        assert len(img.data) == img.step * img.height
        assert img.header.frame_id == info.header.frame_id == names.uav_frame("uav0", names.CAMERA_OPTICAL_FRAME)
        assert (info.width, info.height) == (img.width, img.height)
        # intrinsics of the downscaled image, same FOV as the capture reports
        assert info.k[0] == pytest.approx((img.width / 2) / math.tan(cap.horizontal_fov / 2))
        assert info.k[4] == pytest.approx((img.height / 2) / math.tan(cap.vertical_fov / 2))
        assert (info.k[2], info.k[5]) == ((img.width - 1) / 2, (img.height - 1) / 2)  # pixel centres on integers
        assert cap.horizontal_fov == pytest.approx(spec.horizontal_fov)
        # the capture reports the image actually taken: the coverage model's GSD is the detector's
        assert (cap.image_width, cap.image_height) == (img.width, img.height)
        pixels = np.frombuffer(img.data, np.uint8)
        assert pixels.std() > 5.0  # a textured ground, not a blank frame
    # ground truth: latched, every person, on the terrain, in the zones or at home
    assert peer.truth, log[-2000:]
    gt = peer.truth[-1]
    assert gt.header.frame_id == names.MAP_FRAME and len(gt.poses) == 40 + 2
    pts = np.array([[p.position.x, p.position.y, p.position.z] for p in gt.poses])
    assert np.allclose(pts[:, 2], GROUND)
    expected = people_model.positions(people_model.place_people(TEST_ZONES, 40, 2, seed=2))
    np.testing.assert_allclose(pts[:, :2], expected)
    assert "images_rendered': 3" in log


@pytest.mark.timeout(120)
def test_people_seen_from_low_height_and_walking_ground_truth(tmp_path, new_ros_context):
    """A crowd right under the start point is in the images; walking people's truth updates."""
    crowd = [people_model.ZoneSpec("H", np.array([[-6.0, -4.0], [6.0, -4.0], [6.0, 4.0], [-6.0, 4.0]]), 1.0)]
    params = {"uav_ids": ["uav0"], "max_sim_time": 4.5, "wait_for_coverage_ack": False, "capture_interval": [2.0],
              "publish_images": True, "image_downscale": 8.0, "people_total": 30, "people_operators": 0,
              "start_height": 20.0, "people_walk_speed": 0.5, "ground_truth_period": 1.0}
    peer, log = _run(*new_ros_context(), params, tmp_path, crowd, command=lambda u, k, o: (0.0, 0.0, 0.0, 0.0))  # hover
    assert len(peer.images) == 2
    # the crowd changes the picture: clothing colours far from the grey/green ground
    img = np.frombuffer(peer.images[0].data, np.uint8).reshape(peer.images[0].height, peer.images[0].width, 3)
    saturated = (img.max(axis=2).astype(int) - img.min(axis=2)) > 120
    assert saturated.sum() > 30
    stamps = [stamp_ns(t.header.stamp) for t in peer.truth]
    assert len(stamps) >= 4 and stamps == sorted(stamps)
    first = np.array([[p.position.x, p.position.y] for p in peer.truth[0].poses])
    last = np.array([[p.position.x, p.position.y] for p in peer.truth[-1].poses])
    moved = np.linalg.norm(last - first, axis=1)
    dt = (stamps[-1] - stamps[0]) / 1e9
    assert moved.max() > 0.0 and moved.max() <= 0.5 * dt + 1e-6
