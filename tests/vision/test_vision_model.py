"""The shipped model: same boxes on both backends, stated recall on held-out rendered scenes."""
import numpy as np
import pytest

from yolo_detector.dataset import render_sample
from yolo_detector.detector import DetectorError, PersonDetector, default_model_path, validate_image
from yolo_detector.evaluate import match

# Recall the shipped model is stated to reach on rendered scenes it was not trained on
# (see models/README.md; the measured per-GSD table is src/coverage_tracker/config/recall_measured_yolov8n.csv).
STATED_RECALL = 0.30
HELD_OUT_SEED = 4242  # training used seed 0 (train/val), the recall table seed 7 (test)


@pytest.fixture(scope="module")
def held_out():
    return [render_sample(HELD_OUT_SEED, "test", i, gsd_range=(0.5, 6.5)) for i in range(14)]


def test_shipped_model_exists_and_backends_agree(held_out):
    pt = default_model_path()
    assert pt.is_file() and pt.stat().st_size < 8_000_000 and pt.with_suffix(".onnx").is_file()
    a = PersonDetector(pt, backend="ultralytics", confidence=0.25)
    b = PersonDetector(pt, backend="onnxruntime", confidence=0.25)
    assert a.names.get(0) == "person" and b.names.get(0) == "person"
    image = np.concatenate([np.concatenate([held_out[0][0], held_out[1][0]], axis=1),
                            np.concatenate([held_out[2][0], held_out[3][0]], axis=1)], axis=0)  # 1024 x 1024
    da, db = a.detect(image), b.detect(image)
    assert da.tiles == db.tiles == 9
    assert len(da) == len(db) and len(da) > 0
    order_a, order_b = np.argsort(da.boxes[:, 0]), np.argsort(db.boxes[:, 0])
    np.testing.assert_allclose(da.boxes[order_a], db.boxes[order_b], atol=1.0)
    np.testing.assert_allclose(da.scores[order_a], db.scores[order_b], atol=0.02)


def test_stated_recall_on_held_out_scenes(held_out):
    det = PersonDetector(backend="onnxruntime", confidence=0.5)
    people = hits = fps = 0
    for image, boxes, gsd, _ in held_out:
        d = det.detect(image)
        h, fp = match(boxes, d.boxes, d.scores, 0.5)
        people += len(boxes)
        hits += h
        fps += fp
    assert people >= 40
    recall = hits / people
    precision = hits / max(hits + fps, 1)
    assert recall >= STATED_RECALL, (hits, people)
    assert precision >= 0.5, (hits, fps)


def test_clear_errors():
    with pytest.raises(DetectorError, match="not found"):
        PersonDetector("/nonexistent/model.pt")
    with pytest.raises(DetectorError, match="backend"):
        PersonDetector(backend="tensorrt")
    with pytest.raises(DetectorError, match="confidence"):
        PersonDetector(confidence=1.5)
    with pytest.raises(DetectorError, match="empty"):
        validate_image(np.zeros((0, 10, 3), np.uint8))
    with pytest.raises(DetectorError, match="RGB"):
        validate_image(np.zeros((10, 10, 5), np.uint8))
    with pytest.raises(DetectorError, match="uint8"):
        validate_image(np.full((10, 10, 3), 7.0))
    with pytest.raises(DetectorError, match="numpy"):
        validate_image(b"jpeg bytes")
    assert validate_image(np.zeros((10, 12), np.uint8)).shape == (10, 12, 3)


def test_int8_model_keeps_most_of_the_float_recall(held_out):
    # The int8 model is another detector with its own table beside it; on the same held-out
    # scenes it finds most of what the float model finds, at a similar precision.
    from coverage_tracker.recall import RecallTable, model_table_path

    int8_path = default_model_path().with_name("person_yolov8n_int8.onnx")
    table = RecallTable.load(model_table_path(int8_path))
    assert table.max_gsd_cm >= 11.0
    found = {}
    for name, path in (("float", default_model_path().with_suffix(".onnx")), ("int8", int8_path)):
        det = PersonDetector(path, backend="onnxruntime", confidence=0.5)
        hits = fps = people = 0
        for image, boxes, _, _ in held_out:
            d = det.detect(image)
            h, fp = match(boxes, d.boxes, d.scores, 0.5)
            hits, fps, people = hits + h, fps + fp, people + len(boxes)
        found[name] = (hits, fps, people)
    (hf, ff, _), (hq, fq, _) = found["float"], found["int8"]
    assert hq >= 0.8 * hf, found
    assert hq / max(hq + fq, 1) >= 0.8 * hf / max(hf + ff, 1), found


def test_fine_images_are_detected_at_the_inference_gsd_and_boxes_come_back_full_size():
    """GSD-normalised inference: 0.5-1.0 cm/px renders (people hundreds of pixels tall; a seed
    no table or training set uses) downscaled to 2.5 cm/px first find more people than at
    full size (41 against 34 of 52 when written), with the boxes in the full image's pixels."""
    det = PersonDetector(backend="onnxruntime", confidence=0.5)
    assert det.inference_gsd_cm == 2.5
    assert det.inference_scale(1.25) == pytest.approx(0.5)
    assert det.inference_scale(2.5) == det.inference_scale(6.0) == det.inference_scale(None) == 1.0
    assert det.inference_scale(float("nan")) == det.inference_scale(0.0) == 1.0
    scenes = [render_sample(4343, "test", i, gsd_range=(0.5, 1.0)) for i in range(28)]
    people = hits_full = hits_scaled = 0
    for image, boxes, gsd, _ in scenes:
        full, scaled = det.detect(image), det.detect(image, gsd)
        assert full.scale == 1.0 and scaled.scale == pytest.approx(gsd / 2.5, rel=0.01)
        assert scaled.tiles <= full.tiles
        if len(scaled):
            h, w = image.shape[:2]
            assert scaled.boxes[:, [0, 1]].min() >= -1.0
            assert scaled.boxes[:, 2].max() <= w + 1.0 and scaled.boxes[:, 3].max() <= h + 1.0
        people += len(boxes)
        hits_full += match(boxes, full.boxes, full.scores, 0.5)[0]
        hits_scaled += match(boxes, scaled.boxes, scaled.scores, 0.5)[0]
    assert people >= 40
    assert hits_scaled > hits_full, (hits_scaled, hits_full, people)
    # off: the image as it is
    off = PersonDetector(backend="onnxruntime", confidence=0.5, inference_gsd_cm=0.0)
    image, _, gsd, _ = scenes[0]
    assert off.detect(image, gsd).scale == 1.0
    with pytest.raises(DetectorError, match="inference_gsd_cm"):
        PersonDetector(inference_gsd_cm=-1.0)
