"""Dataset generator (seeded, YOLO labels, GSD per image) and a smoke run of the training script."""
import csv

import cv2
import numpy as np
import pytest

from yolo_detector.dataset import (
    height_for_gsd, make_dataset, render_sample, sample_draws, tile_camera,
)


def test_tile_camera_keeps_the_pixel_angle():
    from sar_common.presets import camera_spec

    for preset in ("zenmuse_x5s", "zenmuse_z30", "mavic_2_enterprise_dual"):
        full, tile = camera_spec(preset), tile_camera(preset)
        assert (tile.image_width, tile.image_height) == (512, 512)
        # Nadir GSD at the same height agrees with the full image's (centre pixels).
        assert max(tile.gsd_cm(50.0)) == pytest.approx(max(full.gsd_cm(50.0)), rel=0.02)
        assert max(tile.gsd_cm(height_for_gsd(tile, 3.0))) == pytest.approx(3.0)


def test_samples_are_seeded_and_labelled(tmp_path):
    a = render_sample(5, "train", 3)
    b = render_sample(5, "train", 3)
    c = render_sample(6, "train", 3)
    np.testing.assert_array_equal(a[0], b[0])
    assert not np.array_equal(a[0], c[0])
    assert sample_draws(5, "train", 3) == (a[3], a[2])
    root = tmp_path / "ds"
    data = make_dataset(root, {"train": 3, "val": 1}, seed=9, gsd_range=(1.0, 2.0), progress=False)
    text = data.read_text()
    assert "train: images/train" in text and "val: images/val" in text and "0: person" in text
    with open(root / "meta_train.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 3
    for r in rows:
        assert 1.0 <= float(r["gsd_cm"]) <= 2.0
        img = cv2.imread(str(root / "images" / "train" / f"{r['name']}.jpg"))
        assert img.shape == (512, 512, 3)
        lines = (root / "labels" / "train" / f"{r['name']}.txt").read_text().splitlines()
        assert len(lines) == int(r["people"])
        for line in lines:
            cls, cx, cy, w, h = (float(v) for v in line.split())
            assert cls == 0 and 0 <= cx <= 1 and 0 <= cy <= 1 and 0 < w <= 1 and 0 < h <= 1
            # A person (0.25 to 1.8 m long) at 1-2 cm/px spans 10 to 200 px.
            assert 5 / 512 < max(w, h) < 250 / 512
    # Resume: existing samples are not re-rendered but reported the same.
    before = (root / "images" / "train" / "train_00000.jpg").stat().st_mtime_ns
    make_dataset(root, {"train": 3, "val": 1}, seed=9, gsd_range=(1.0, 2.0), progress=False)
    assert (root / "images" / "train" / "train_00000.jpg").stat().st_mtime_ns == before
    with pytest.raises(ValueError):
        make_dataset(root, {"bogus": 1}, progress=False)


def test_training_smoke(tmp_path):
    from yolo_detector.train import main

    out = tmp_path / "smoke.pt"
    assert main(["--smoke", "--out", str(out), "--workdir", str(tmp_path), "--threads", "1"]) == 0
    assert out.is_file() and out.stat().st_size > 1_000_000
    from yolo_detector.detector import PersonDetector

    det = PersonDetector(out, confidence=0.5)
    result = det.detect(np.zeros((600, 600, 3), np.uint8))
    assert result.tiles == 4 and result.boxes.shape[1] == 4
    # a run stopped early is shipped the same way from its folder
    again = tmp_path / "again.pt"
    assert main(["--finalize", str(tmp_path / "runs" / "smoke"), "--out", str(again)]) == 0
    assert PersonDetector(again, confidence=0.5).detect(np.zeros((600, 600, 3), np.uint8)).tiles == 4
    assert main(["--finalize", str(tmp_path / "no_run"), "--out", str(tmp_path / "x.pt")]) == 2
