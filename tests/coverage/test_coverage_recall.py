"""Recall table loading and lookup (the paper's Table 1)."""
from pathlib import Path

import numpy as np
import pytest

from coverage_tracker.recall import (RECALL_DETECTOR_SETTINGS, RecallTable, RecallTableError, default_table_path,
                                     measured_table_path, measured_with_comment, model_table_path, paper_table_path)

PAPER_TABLE_1 = [
    (0.5, 1.0, 0.95), (1.0, 1.5, 0.977), (1.5, 2.0, 0.956), (2.0, 2.5, 0.953),
    (2.5, 3.0, 0.897), (3.0, 3.5, 0.881), (3.5, 4.0, 0.781), (4.0, 4.5, 0.796),
    (4.5, 5.0, 0.719), (5.0, 5.5, 0.699), (5.5, 6.0, 0.621), (6.0, 6.5, 0.142),
]


def test_coverage_default_table_is_table_1_and_the_measured_one_is_kept():
    # image-free simulation models the paper's detector: the default is Table 1
    assert RecallTable.load().source == str(default_table_path()) == str(paper_table_path())
    measured = RecallTable.load(measured_table_path())
    assert Path(measured_table_path()).name == "recall_measured_yolov8n.csv"
    # The measured table starts at the paper's 0.5 cm/px, in 0.5 cm/px bins.
    assert measured.min_gsd_cm == 0.5
    np.testing.assert_allclose(measured.gsd_max_cm - measured.gsd_min_cm, 0.5)
    assert np.all((measured.recall >= 0) & (measured.recall <= 1))
    assert model_table_path("/x/models/my_yolo.onnx") == Path("/x/models/my_yolo.recall.csv")
    # it covers every GSD the missions meet (X5S / 8 at 55 m: 10.6 cm/px), >= 50 people a bin, 95 % interval
    assert measured.max_gsd_cm >= 11.0
    import csv
    rows = list(csv.DictReader(line for line in open(measured_table_path(), encoding="utf-8")
                               if not line.startswith("#")))
    assert len(rows) == measured.recall.size
    for r in rows:
        assert int(r["people"]) >= 50
        assert float(r["recall_ci95_lo"]) <= float(r["recall"]) <= float(r["recall_ci95_hi"])
        assert float(r["recall"]) == pytest.approx(int(r["detected"]) / int(r["people"]), abs=1e-4)
    table = RecallTable.load(paper_table_path())
    assert Path(paper_table_path()).name == "recall_paper_table1.csv"
    np.testing.assert_array_equal(table.gsd_min_cm, [r[0] for r in PAPER_TABLE_1])
    np.testing.assert_array_equal(table.gsd_max_cm, [r[1] for r in PAPER_TABLE_1])
    np.testing.assert_array_equal(table.recall, [r[2] for r in PAPER_TABLE_1])
    # Bin centres give each bin's value.
    centres = np.array([(lo + hi) / 2 for lo, hi, _ in PAPER_TABLE_1])
    np.testing.assert_array_equal(table.recall_at(centres), [r[2] for r in PAPER_TABLE_1])


def test_coverage_recall_edges():
    table = RecallTable.load(paper_table_path())
    got = table.recall_at(np.array([0.01, 0.5, 0.999, 1.0, 3.0, 6.4999, 6.5, 6.5001, 50.0, np.nan]))
    np.testing.assert_array_equal(got, [0.95, 0.95, 0.95, 0.977, 0.881, 0.142, 0.142, 0.0, 0.0, 0.0])
    assert table.recall_at(2.2).shape == ()
    assert table.max_gsd_cm == 6.5
    assert table.recall_at(np.zeros((3, 4))).shape == (3, 4)


def test_coverage_recall_generic_loader_with_extra_columns(tmp_path):
    path = tmp_path / "t.csv"
    path.write_text("# measured\n\nrecall,gsd_max_cm,gsd_min_cm,n_images\n0.9,2,1,10\n0.5,4,2,7\n")
    table = RecallTable.load(path)
    np.testing.assert_array_equal(table.recall_at(np.array([0.5, 1.5, 2.0, 3.9, 4.0, 4.1])), [0.9, 0.9, 0.5, 0.5, 0.5, 0.0])


@pytest.mark.parametrize(
    "text, message",
    [
        ("gsd_min_cm,gsd_max_cm,recall\n1,2,0.9\n1.5,3,0.8\n", "overlaps"),
        ("gsd_min_cm,gsd_max_cm,recall\n1,2,0.9\n2.5,3,0.8\n", "gap"),
        ("gsd_min_cm,gsd_max_cm,recall\n1,2,1.2\n", "outside [0, 1]"),
        ("gsd_min_cm,gsd_max_cm,recall\n2,1,0.5\n", "empty or reversed"),
        ("gsd_min,gsd_max_cm,recall\n1,2,0.5\n", "lacks column"),
        ("gsd_min_cm,gsd_max_cm,recall\n1,2,abc\n", ":2: not a number"),
        ("gsd_min_cm,gsd_max_cm,recall\n1,2\n", "expected 3 fields"),
        ("gsd_min_cm,gsd_max_cm,recall\n", "no bins"),
        ("# only comments\n", "no header"),
        ("gsd_min_cm,gsd_max_cm,recall\n1,2,nan\n", "finite"),
        ("# measured_with: {confidence: 0.5}\ngsd_min_cm,gsd_max_cm,recall\n1,2,0.5\n", ":1: 'measured_with:' is not JSON"),
        ("# measured_with: [0.5]\ngsd_min_cm,gsd_max_cm,recall\n1,2,0.5\n", "must be a JSON object"),
        ('# measured_with: {}\n#measured_with: {"iou": 0.5}\ngsd_min_cm,gsd_max_cm,recall\n1,2,0.5\n',
         ":2: a second 'measured_with:'"),
    ],
)
def test_coverage_recall_bad_files(tmp_path, text, message):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(RecallTableError, match=message.replace("[", r"\[").replace("]", r"\]")):
        RecallTable.load(path)


def test_coverage_recall_missing_file(tmp_path):
    with pytest.raises(RecallTableError, match="cannot read"):
        RecallTable.load(tmp_path / "nope.csv")


def test_a_table_records_the_detector_settings_it_was_measured_at(tmp_path):
    settings = {"confidence": 0.5, "iou": 0.45, "tile_size": 512, "min_overlap": 100, "inference_gsd_cm": 2.5,
                "model": "m.onnx"}
    path = tmp_path / "t.csv"
    path.write_text(f"# a table\n# {measured_with_comment(settings)}\ngsd_min_cm,gsd_max_cm,recall\n1,2,0.9\n")
    table = RecallTable.load(path)
    assert table.measured_with == settings
    flown = {"confidence": 0.5, "iou": 0.45, "tile_size": 512, "min_overlap": 100, "inference_gsd_cm": 2.5}
    assert table.setting_mismatches(flown) == []
    assert table.setting_mismatches({**flown, "confidence": 0.4, "inference_gsd_cm": 0.0}) == [
        "confidence 0.4 (table: 0.5)", "inference_gsd_cm 0.0 (table: 2.5)"]
    assert table.setting_mismatches({"confidence": 0.5 + 1e-13}) == []  # a YAML float, not another value
    # a table that does not say (hand-written, or older) cannot be checked: nothing to compare
    assert RecallTable.load(paper_table_path()).measured_with == {}
    assert RecallTable.load(paper_table_path()).setting_mismatches({**flown, "confidence": 0.1}) == []


def test_the_shipped_tables_record_the_shipped_models_and_the_nodes_defaults():
    """Retrained weights or a changed node default without a re-measured table fail here."""
    import hashlib

    import yaml

    models = Path(__file__).resolve().parents[2] / "src" / "yolo_detector" / "models"
    node = yaml.safe_load((models.parent / "config" / "yolo_detector.yaml").read_text())["yolo_detector"]
    defaults = node["ros__parameters"]
    for table_path, model in ((measured_table_path(), "person_yolov8n.onnx"),
                              (models / "person_yolov8n_int8.recall.csv", "person_yolov8n_int8.onnx")):
        table = RecallTable.load(table_path)
        assert table.measured_with["model"] == model
        assert table.measured_with["model_sha256"] == hashlib.sha256((models / model).read_bytes()).hexdigest()
        assert table.setting_mismatches(defaults) == []
        assert set(RECALL_DETECTOR_SETTINGS) <= set(table.measured_with) & set(defaults)
