"""Evaluation tool: recall per GSD bin reproduces a hand-computed table; output loads as a recall table."""
import csv

import cv2
import numpy as np
import pytest

from coverage_tracker.recall import RecallTable
from yolo_detector.evaluate import (
    EvaluationError, evaluate, gsd_bins, main, match, read_yolo_file, recall_table, write_recall_csv,
)

W, H = 200, 100


def _yolo(box, score=None, cls=0):
    x0, y0, x1, y1 = box
    s = f"{cls} {(x0 + x1) / 2 / W:.6f} {(y0 + y1) / 2 / H:.6f} {(x1 - x0) / W:.6f} {(y1 - y0) / H:.6f}"
    return s + (f" {score}" if score is not None else "")


@pytest.fixture()
def labelled_set(tmp_path):
    """Four images; ground truth and detections chosen so the recall is easy to count by hand."""
    images, labels, preds = tmp_path / "images", tmp_path / "labels", tmp_path / "preds"
    for d in (images, labels, preds):
        d.mkdir()
    p1, p2, p3 = (10, 10, 30, 30), (100, 50, 120, 70), (150, 10, 170, 30)
    scenes = {
        # name: (gsd, people, detections with scores)
        "a": (0.7, [p1, p2], [(p1, 0.9), ((50, 50, 60, 60), 0.8)]),          # 1 of 2, 1 FP
        "b": (0.9, [p1], [((10, 10, 30, 22), 0.9)]),                          # IoU 0.6 -> hit
        "c": (0.95, [p2], [((100, 50, 120, 62), 0.9)]),                       # IoU 12/20 = 0.6 -> hit
        "d": (1.2, [p1, p2, p3], [(p1, 0.6), (p2, 0.7), (p3, 0.8), (p3, 0.5)]),  # 3 of 3, duplicate = 1 FP
        "e": (6.5, [p1, p2], [((12, 12, 32, 32), 0.9), ((105, 58, 125, 78), 0.9)]),  # IoU .68 hit, .22 miss
        "f": (3.1, [], [(p1, 0.9)]),                                          # no people, 1 FP
    }
    gsd_rows = []
    for name, (gsd, gt, det) in scenes.items():
        cv2.imwrite(str(images / f"{name}.png"), np.zeros((H, W, 3), np.uint8))
        (labels / f"{name}.txt").write_text("\n".join(_yolo(b) for b in gt) + "\n")
        (preds / f"{name}.txt").write_text("\n".join(_yolo(b, s) for b, s in det) + "\n")
        gsd_rows.append((name + ".png", gsd))
    with open(tmp_path / "gsd.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["name", "gsd_cm"])
        w.writerows(gsd_rows)
    return tmp_path


def test_hand_computed_recall_table(labelled_set, tmp_path):
    from yolo_detector.evaluate import read_gsd_csv

    gsd = read_gsd_csv(labelled_set / "gsd.csv")
    records = evaluate(labelled_set / "images", labelled_set / "labels", gsd, predictions_dir=labelled_set / "preds")
    bins = recall_table(records, gsd_bins(0.5, 6.5, 0.5))
    by_lo = {b.gsd_min: b for b in bins}
    # [0.5, 1.0): images a, b, c -> people 2 + 1 + 1 = 4, detected 1 + 1 + 1 = 3
    assert (by_lo[0.5].people, by_lo[0.5].detected, by_lo[0.5].false_positives) == (4, 3, 1)
    assert by_lo[0.5].recall == pytest.approx(0.75)
    # [1.0, 1.5): image d -> 3/3, duplicate is a false positive
    assert (by_lo[1.0].people, by_lo[1.0].detected, by_lo[1.0].false_positives) == (3, 3, 1)
    # [6.0, 6.5]: image e (GSD 6.5 on the closed last edge) -> 1/2
    assert (by_lo[6.0].people, by_lo[6.0].detected) == (2, 1)
    # [3.0, 3.5): image f, no people -> unmeasurable
    assert by_lo[3.0].people == 0 and by_lo[3.0].false_positives == 1 and np.isnan(by_lo[3.0].recall)
    with pytest.raises(EvaluationError, match="no labelled people"):
        write_recall_csv(tmp_path / "r.csv", bins)
    out = tmp_path / "recall.csv"
    write_recall_csv(out, bins, empty="zero", header="test table")
    table = RecallTable.load(out)  # the coverage model's loader accepts it
    assert table.recall_at(0.6) == pytest.approx(0.75)
    assert table.recall_at(1.2) == pytest.approx(1.0)
    assert table.recall_at(6.5) == pytest.approx(0.5)
    assert table.recall_at(3.2) == 0.0


def test_cli_writes_table(labelled_set, tmp_path, capsys):
    out = tmp_path / "cli.csv"
    rc = main(["--images", str(labelled_set / "images"), "--labels", str(labelled_set / "labels"),
               "--gsd-csv", str(labelled_set / "gsd.csv"), "--predictions", str(labelled_set / "preds"),
               "--empty-bins", "zero", "--out", str(out)])
    assert rc == 0
    assert "overall recall 7/9" in capsys.readouterr().out
    rows = list(csv.DictReader(line for line in out.read_text().splitlines() if not line.startswith("#")))
    assert [r["recall"] for r in rows][:2] == ["0.7500", "1.0000"]
    # Wilson 95 % interval of 3/4 (centre 0.6275, half-width 0.3269) and precision 3/(3+1)
    assert (rows[0]["recall_ci95_lo"], rows[0]["recall_ci95_hi"], rows[0]["precision"]) == ("0.3006", "0.9544", "0.7500")
    assert b"\r" not in out.read_bytes()  # one line ending, the comments' and the rows'
    # Bins with fewer people than --min-people are refused
    assert main(["--images", str(labelled_set / "images"), "--labels", str(labelled_set / "labels"),
                 "--gsd-csv", str(labelled_set / "gsd.csv"), "--predictions", str(labelled_set / "preds"),
                 "--empty-bins", "zero", "--min-people", "4", "--out", str(tmp_path / "y.csv")]) == 2
    # Without --empty-bins zero the empty bins are an error, reported with exit code 2.
    assert main(["--images", str(labelled_set / "images"), "--labels", str(labelled_set / "labels"),
                 "--gsd-csv", str(labelled_set / "gsd.csv"), "--predictions", str(labelled_set / "preds"),
                 "--out", str(tmp_path / "x.csv")]) == 2


def test_a_table_measured_with_a_model_records_its_settings(labelled_set, tmp_path):
    import hashlib

    from coverage_tracker.recall import RECALL_DETECTOR_SETTINGS
    from yolo_detector.detector import default_model_path

    out = tmp_path / "model.csv"
    assert main(["--images", str(labelled_set / "images"), "--labels", str(labelled_set / "labels"),
                 "--gsd-csv", str(labelled_set / "gsd.csv"), "--backend", "onnxruntime", "--confidence", "0.4",
                 "--inference-gsd", "3", "--empty-bins", "zero", "--out", str(out)]) == 0
    recorded = RecallTable.load(out).measured_with
    model = default_model_path().with_suffix(".onnx")
    assert set(RECALL_DETECTOR_SETTINGS) <= set(recorded)
    assert (recorded["confidence"], recorded["inference_gsd_cm"], recorded["iou"]) == (0.4, 3.0, 0.5)
    assert (recorded["tile_size"], recorded["min_overlap"], recorded["backend"]) == (512, 100, "onnxruntime")
    assert recorded["model"] == model.name
    assert recorded["model_sha256"] == hashlib.sha256(model.read_bytes()).hexdigest()
    # and the CPU it ran on: an int8 model's detections depend on the CPU's integer kernels
    measured_on = [line for line in out.read_text().splitlines() if line.startswith("# measured on: ")]
    assert len(measured_on) == 1 and "onnxruntime " in measured_on[0], out.read_text()[:600]
    # detections from elsewhere: the settings are unknown, so the table records none
    main(["--images", str(labelled_set / "images"), "--labels", str(labelled_set / "labels"),
          "--gsd-csv", str(labelled_set / "gsd.csv"), "--predictions", str(labelled_set / "preds"),
          "--empty-bins", "zero", "--out", str(tmp_path / "preds.csv")])
    assert RecallTable.load(tmp_path / "preds.csv").measured_with == {}


def test_the_cpu_description_names_the_model_and_its_integer_kernel_flags(tmp_path):
    from yolo_detector.evaluate import cpu_description

    cpuinfo = tmp_path / "cpuinfo"
    cpuinfo.write_text("processor\t: 0\nmodel name\t: AMD EPYC\nflags\t\t: fpu sse avx2 avx512f avx512_vnni\n")
    assert cpu_description(cpuinfo) == "AMD EPYC; avx2 avx512f avx512_vnni"
    cpuinfo.write_text("processor\t: 0\nmodel name\t: Old CPU\nflags\t\t: fpu sse sse2\n")
    assert cpu_description(cpuinfo) == "Old CPU; no avx2 or vnni"
    assert cpu_description(tmp_path / "missing") == "unknown CPU"


def test_matching_is_one_to_one_and_bad_labels_are_reported(tmp_path):
    gt = np.array([[0, 0, 10, 10.0]])
    det = np.array([[0, 0, 10, 10.0], [0, 0, 10, 10.0]])
    assert match(gt, det, np.array([0.5, 0.9])) == (1, 1)
    assert match(np.zeros((0, 4)), det, np.array([0.5, 0.9])) == (0, 2)
    bad = tmp_path / "bad.txt"
    bad.write_text("0 0.5 0.5 nan 0.1\n")
    with pytest.raises(EvaluationError, match="finite"):
        read_yolo_file(bad, 10, 10)
    bad.write_text("0 0.5 abc 0.1 0.1\n")
    with pytest.raises(EvaluationError, match="not a number"):
        read_yolo_file(bad, 10, 10)


def test_a_detector_is_given_each_images_gsd(labelled_set):
    """The GSD of the CSV reaches the detector (it selects GSD-normalised inference)."""
    from yolo_detector.detector import Detections
    from yolo_detector.evaluate import read_gsd_csv

    class Recording:
        def __init__(self):
            self.calls = []

        def detect(self, image, gsd_cm=None):
            self.calls.append((image.shape, gsd_cm))
            return Detections(np.zeros((0, 4)), np.zeros(0), np.zeros(0, dtype=int))

    detector = Recording()
    gsd = read_gsd_csv(labelled_set / "gsd.csv")
    records = evaluate(labelled_set / "images", labelled_set / "labels", gsd, detector=detector)
    assert [g for _, g in detector.calls] == [0.7, 0.9, 0.95, 1.2, 6.5, 3.1]  # images a-f, sorted
    assert all(shape == (H, W, 3) for shape, _ in detector.calls)
    assert [r[2] for r in records] == [0] * 6
