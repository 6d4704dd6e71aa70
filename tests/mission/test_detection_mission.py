"""Camera and YOLO detector in the loop over DDS, through the harness, and Figure 14.

A 40 s mission (simple controller, HEDAC) with sim_uav rendering every capture at 1/8 of
the X5S resolution (660 x 371, so 8 x the preset's GSD) and one yolo_detector on uav0.
What the detector can see: at 55 m such an image has 10.6 cm/px and a 0.5 m person is
about 5 px, beyond the 0.5-6.5 cm/px the model was trained on; during the climb over
the home point (5 to 45 m) the two operators standing there are at 1 to 8 cm/px. The
zones are hundreds of metres away, so the people found are the operators. The detector
runs at its defaults, the settings its recall table was measured at (the mission refuses
others); the shipped model finds both operators at confidence 0.5 (8 detections, the
first scored 0.54 and 0.68).

Everything is checked from the MCAP with rosbags, independently of the report's code.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import shapely

from sar_mission.harness import run_mission
from sar_mission.mission_config import CameraConfig, default_mission_path, load_mission, parse_mission

pytestmark = pytest.mark.slow

DURATION_S = 40.0
DOWNSCALE = 8.0
RADIUS = 3.0  # the report's match radius


def read_topic(mcap: Path, topic: str) -> list:
    from rosbags.highlevel import AnyReader

    with AnyReader([mcap]) as reader:
        connections = [c for c in reader.connections if c.topic == topic]
        if not connections:
            return []
        return [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages(connections=connections)]


def stamp(msg) -> float:
    return msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec


@pytest.fixture(scope="module")
def detection_run(tmp_path_factory, new_ros_domain):
    config = load_mission(default_mission_path())
    config.end_sim_time = DURATION_S
    config.end_eta_target = 1.0
    config.controller = "simple"
    config.camera = CameraConfig(images=True, downscale=DOWNSCALE, detector=True)
    config.nodes = {"detector_uav0": {"backend": "onnxruntime"}}
    run_dir = tmp_path_factory.mktemp("detection")
    result = run_mission(config, run_dir, domain_id=new_ros_domain(), progress=False)
    return run_dir, result


def test_camera_yaml_is_validated():
    base = {"mission": {"uavs": [{"id": "uav0", "preset": "matrice_210_v2", "camera": "zenmuse_x5s"}]}}
    assert parse_mission(base).camera == CameraConfig(images=False, downscale=8.0, detector=False)
    with_detector = {"mission": {**base["mission"], "camera": {"detector": True, "downscale": 4}}}
    assert parse_mission(with_detector).camera == CameraConfig(images=True, downscale=4.0, detector=True)
    for bad, message in (({"downscale": 0.5}, r"\[1, 256\]"), ({"images": "yes"}, "true or false"),
                         ({"zoom": 2}, "unknown key"), ([1], "mapping")):
        with pytest.raises(ValueError, match=message):
            parse_mission({"mission": {**base["mission"], "camera": bad}})


@pytest.mark.timeout(300)
def test_detections_arrive_and_are_recorded(detection_run):
    run_dir, result = detection_run
    assert result.ok, result.reason
    mcap = run_dir / "mission.mcap"
    captures = read_topic(mcap, "/uav0/camera/capture")
    images = read_topic(mcap, "/uav0/camera/image_raw")
    infos = read_topic(mcap, "/uav0/camera/camera_info")
    detections = read_topic(mcap, "/uav0/detections")
    assert len(captures) >= DURATION_S / 2.0 - 1
    capture_at = {stamp(c): c for c in captures}
    # every capture had its image and camera info, with the same stamp
    assert sorted(stamp(i) for i in images) == sorted(capture_at)
    assert sorted(stamp(i) for i in infos) == sorted(capture_at)
    for img, info in zip(images, infos):
        cap = capture_at[stamp(img)]
        assert (img.width, img.height, img.encoding) == (660, 371, "rgb8")
        assert (info.width, info.height) == (660, 371)
        assert info.k[0] == pytest.approx(330.0 / math.tan(cap.horizontal_fov / 2))
    # the detector answered every image, whatever the machine's speed: the simulation sends
    # each only once the last is answered and the harness waits for the last answer at the end
    assert sorted(stamp(d) for d in detections) == sorted(capture_at)
    events = [json.loads(e.data) for e in read_topic(mcap, "/mission/events")]
    assert not [e for e in events if e.get("party") == "detector"], events
    for d in detections:
        cap = capture_at[stamp(d)]
        assert d.uav_id == "uav0" and (d.image_width, d.image_height) == (660, 371)
        assert d.camera_pose.position.z == cap.camera_pose.position.z
        assert d.image_sequence == cap.sequence
    assert sum(len(d.detections) for d in detections) >= 1


@pytest.mark.timeout(300)
def test_figure14_data_is_consistent_with_ground_truth(detection_run):
    run_dir, result = detection_run
    mcap = run_dir / "mission.mcap"
    summary = json.loads((run_dir / "summary.json").read_text())
    det = summary["detection"]
    assert (run_dir / "figure14.png").stat().st_size > 10_000

    # ground truth: 78 people in the zones in proportion to Table 5, two operators at home
    truth = read_topic(mcap, "/evaluation/people")
    assert truth
    gt = np.array([[p.position.x, p.position.y] for p in truth[-1].poses])
    assert len(gt) == det["people"] == 80
    area = read_topic(mcap, "/search/area")[-1]
    counts = {}
    for zone in area.zones:
        poly = shapely.Polygon([(p.x, p.y) for p in zone.polygon.points])
        counts[zone.name] = int(shapely.contains_xy(poly, gt[:, 0], gt[:, 1]).sum())
    assert counts == {"A": 25, "B": 27, "C": 26}
    assert (np.hypot(gt[:, 0], gt[:, 1]) < 2.5).sum() == 2

    # recompute the matching from the recorded detections (people do not walk by default)
    assert all(np.array_equal(gt, [[p.position.x, p.position.y] for p in t.poses]) for t in truth)
    rows = []
    for msg in read_topic(mcap, "/uav0/detections"):
        for d in msg.detections:
            if d.ground_valid:
                rows.append((stamp(msg), d.ground_position.x, d.ground_position.y))
    rows.sort()
    matched, first = 0, {}
    for t, x, y in rows:
        dist = np.hypot(gt[:, 0] - x, gt[:, 1] - y)
        j = int(np.argmin(dist))
        if dist[j] <= RADIUS:
            matched += 1
            first.setdefault(j, t)
    assert det["detections_georeferenced"] == len(rows)
    assert det["detections_matched"] == matched
    assert det["fp"] == len(rows) - matched
    assert det["precision"] == pytest.approx(matched / len(rows))
    assert det["tp"] == len(first) >= 1          # the operators were seen during the climb
    assert det["tp"] + det["fn"] == det["people"]
    assert det["recall"] == pytest.approx(len(first) / 80)
    assert det["tp"] <= det["people_in_view"] <= det["people"]
    assert det["fn_in_view"] == det["people_in_view"] - det["tp"]

    # first detections: the earliest matched detection of each person, within the radius
    t0 = summary["run"]["sim_start_s"]
    firsts = det["first_detections"]
    assert sorted(f["person"] for f in firsts) == sorted(first)
    for f in firsts:
        assert f["t_s"] == pytest.approx(first[f["person"]] - t0)
        assert math.hypot(f["x_m"] - gt[f["person"], 0], f["y_m"] - gt[f["person"], 1]) <= RADIUS
    # the detected fraction over time: non-decreasing, at most 1, ends at tp / people
    t, frac = np.array(det["detected_fraction"]["t_s"]), np.array(det["detected_fraction"]["fraction"])
    assert len(t) == len(frac) == det["tp"]
    assert np.all(np.diff(t) >= 0) and np.all(np.diff(frac) > 0) and np.all(frac <= 1.0)
    assert frac[-1] == pytest.approx(det["final_detected_fraction"]) == pytest.approx(det["recall"])
    # predicted eta alongside: the recorded search status
    status = read_topic(mcap, "/search/status")
    assert det["final_eta"] == pytest.approx(status[-1].eta)
    assert len(det["eta_at_first_detections"]) == det["tp"]
    assert all(0.0 <= e <= det["final_eta"] + 1e-12 for e in det["eta_at_first_detections"])
    # the coverage model used the table measured for the detector in the loop, which reaches
    # the rendered GSD, so the predicted eta rises (it stayed 0 with a table ending at 6.5 cm/px)
    sensing = summary["sensing_model"]
    assert Path(sensing["recall_table"]).name == "recall_measured_yolov8n.csv" and sensing["detector_in_loop"]
    assert sensing["recall_table_gsd_cm"][1] >= sensing["nadir_gsd_cm_min_goal"]["uav0"][1]
    assert sensing["detector_settings"]["uav0"]["confidence"] == sensing["recall_table_measured_with"]["confidence"]
    assert det["final_eta"] > 0
