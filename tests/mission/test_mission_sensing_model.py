"""The mission decides the recall table (the detector that produces the detections) and
refuses a table that does not reach the GSD it flies at (no silent eta = 0)."""
from __future__ import annotations

import json

import pytest

from coverage_tracker.recall import file_sha256, measured_table_path, paper_table_path
from sar_mission.mission_config import (CameraConfig, MissionConfigError, default_mission_path, load_mission,
                                        node_parameters, sensing_model)

TABLE = "gsd_min_cm,gsd_max_cm,recall\n0.5,6.5,0.8\n"


def _mission(**camera):
    config = load_mission(default_mission_path())
    if camera:
        config.camera = CameraConfig(**camera)
    return config


def test_image_free_mission_uses_table_1_and_records_it(tmp_path):
    config = _mission()
    params = node_parameters(config, tmp_path, "r1")
    assert params["coverage_node"]["recall_table"] == str(paper_table_path())
    record = json.loads(params["mcap_recorder"]["metadata"])["sensing_model"]
    assert record["recall_table"] == str(paper_table_path())
    assert record["recall_table_sha256"] == file_sha256(paper_table_path())
    assert record["coverage_model"] == "independent_looks"
    assert json.loads(record["capture_interval_s"]) == {"uav0": 2.0}
    assert all(isinstance(v, str) for v in record.values())  # MCAP metadata holds strings


def test_detector_in_the_loop_uses_the_models_table(tmp_path):
    config = _mission(images=True, detector=True, downscale=4.0)
    assert sensing_model(config)["recall_table"] == str(measured_table_path())
    config.nodes = {"detector_uav0": {"model_path": "/opt/models/person_yolov8n.onnx"}}  # the shipped model
    assert sensing_model(config)["recall_table"] == str(measured_table_path())
    model = tmp_path / "mine.onnx"
    model.write_bytes(b"")
    config.nodes = {"detector_uav0": {"model_path": str(model)}}
    with pytest.raises(MissionConfigError, match="no recall table for the detector model"):
        sensing_model(config)
    (tmp_path / "mine.recall.csv").write_text("gsd_min_cm,gsd_max_cm,recall\n0.5,12,0.7\n")
    assert sensing_model(config)["recall_table"] == str(tmp_path / "mine.recall.csv")


def test_a_table_short_of_the_missions_gsd_is_an_error(tmp_path):
    short = tmp_path / "short.csv"
    short.write_text(TABLE)
    config = _mission(images=True, detector=True, downscale=8.0)  # X5S / 8 at 55 m: 10.6 cm/px
    config.nodes = {"coverage_node": {"recall_table": str(short)}}
    with pytest.raises(MissionConfigError, match=r"10\.56 cm/px, beyond the recall table"):
        node_parameters(config, tmp_path, "r2")
    config.camera = CameraConfig(images=True, detector=True, downscale=4.0)  # 5.3 cm/px
    assert node_parameters(config, tmp_path, "r3")["coverage_node"]["recall_table"] == str(short)


def test_a_detector_flying_other_settings_than_its_table_is_refused(tmp_path):
    config = _mission(images=True, detector=True, downscale=4.0)
    record = sensing_model(config)  # the node's defaults: the shipped table's settings
    assert record["detector_settings"]["uav0"] == {"confidence": 0.5, "iou": 0.5, "tile_size": 512,
                                                   "min_overlap": 100, "inference_gsd_cm": 2.5}
    assert record["recall_table_measured_with"]["inference_gsd_cm"] == 2.5
    for setting, value in (("confidence", 0.4), ("inference_gsd_cm", 0.0), ("tile_size", 640)):
        config.nodes = {"detector_uav0": {setting: value}}
        with pytest.raises(MissionConfigError, match=rf"detector_uav0 flies {setting} {value} \(table: "):
            node_parameters(config, tmp_path, "r4")
    # the user's own table, chosen by hand, is checked too if it records its settings
    mine = tmp_path / "mine.csv"
    mine.write_text('# measured_with: {"confidence": 0.4}\ngsd_min_cm,gsd_max_cm,recall\n0.5,12,0.7\n')
    config.nodes = {"coverage_node": {"recall_table": str(mine)}, "detector_uav0": {"confidence": 0.4}}
    assert sensing_model(config)["recall_table_measured_with"] == {"confidence": 0.4}
    config.nodes["detector_uav0"] = {}
    with pytest.raises(MissionConfigError, match=r"confidence 0\.5 \(table: 0\.4\)"):
        sensing_model(config)
    # a table that does not say cannot be checked: flown, and the record says so
    mine.write_text("gsd_min_cm,gsd_max_cm,recall\n0.5,12,0.7\n")
    record = json.loads(node_parameters(config, tmp_path, "r5")["mcap_recorder"]["metadata"])["sensing_model"]
    assert json.loads(record["recall_table_measured_with"]) is None
    assert json.loads(record["detector_settings"])["uav0"]["confidence"] == 0.5
    # image-free: the paper's detector, no detector settings
    assert sensing_model(_mission())["detector_settings"] is None
