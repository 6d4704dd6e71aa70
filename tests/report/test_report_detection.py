"""Figure 14's numbers (sar_mission.report.detection_evaluation) on hand-made detections."""
import math

import numpy as np
import pytest

from sar_mission.mcap_data import Capture, DetectionData
from sar_mission.report import detection_evaluation, plot_figure14, truth_at


def _data(det_rows, truth_t=(0.0,), truth=None, captures=()):
    people = truth if truth is not None else [np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [50.0, 50.0, 0.0]])]
    rows = np.array(det_rows, dtype=float).reshape(-1, 5)  # t, x, y, z, score
    return DetectionData(det_t=rows[:, 0], det_uav=["uav0"] * len(rows), det_position=rows[:, 1:4],
                         det_score=rows[:, 4], images={"uav0": 5}, truth_t=np.array(truth_t, dtype=float),
                         truth=list(people), captures=list(captures))


def test_matching_first_detections_and_counts():
    nan = math.nan
    data = _data([
        (4.0, 10.5, 0.5, 0.0, 0.9),    # person 1 (0.71 m)
        (2.0, 0.0, 2.9, 0.0, 0.8),     # person 0, first (2.9 m, inside 3 m)
        (6.0, 0.2, 0.0, 0.0, 0.7),     # person 0 again
        (6.0, 30.0, 30.0, 0.0, 0.6),   # nobody: a false positive
        (8.0, 0.0, 3.2, 0.0, 0.6),     # 3.2 m from person 0: a false positive
        (8.0, nan, nan, nan, 0.5),     # not georeferenced: neither
    ])
    ev = detection_evaluation(data, np.array([0.0, 5.0, 10.0]), np.array([0.0, 0.2, 0.4]), t0=1.0)
    assert (ev["people"], ev["detections_total"], ev["detections_georeferenced"]) == (3, 6, 5)
    assert (ev["detections_matched"], ev["tp"], ev["fp"], ev["fn"]) == (3, 2, 2, 1)
    assert ev["precision"] == pytest.approx(3 / 5) and ev["recall"] == pytest.approx(2 / 3)
    assert [(f["person"], f["t_s"]) for f in ev["first_detections"]] == [(0, 1.0), (1, 3.0)]
    assert ev["first_detections"][0]["distance_m"] == pytest.approx(2.9)
    assert ev["detected_fraction"] == {"t_s": [1.0, 3.0], "fraction": [pytest.approx(1 / 3), pytest.approx(2 / 3)]}
    assert ev["final_eta"] == 0.4
    # status times minus t0 = (-1, 4, 9) s: eta at 1 s and 3 s
    assert ev["eta_at_first_detections"] == [pytest.approx(0.08), pytest.approx(0.16)]
    tighter = detection_evaluation(data, radius=1.0)
    assert (tighter["tp"], tighter["detections_matched"]) == (2, 2)
    with pytest.raises(ValueError, match="radius"):
        detection_evaluation(data, radius=0.0)


def test_walking_truth_is_interpolated_and_in_view_counted():
    a = np.array([[0.0, 0.0, 0.0], [100.0, 0.0, 0.0]])
    b = a + [[10.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
    np.testing.assert_allclose(truth_at(_data([], (0.0, 10.0), [a, b]), 5.0), a + [[5.0, 0, 0], [0, 0, 0]])
    # a nadir camera 50 m over the origin (optical z down: quaternion of a 180 deg roll)
    cap = Capture("uav0", 5.0, np.array([0.0, 0.0, 50.0]), np.array([1.0, 0.0, 0.0, 0.0]), 1.0, 0.6)
    data = _data([(5.0, 5.2, 0.0, 0.0, 0.9)], (0.0, 10.0), [a, b], [cap])
    ev = detection_evaluation(data)
    assert ev["tp"] == 1 and ev["first_detections"][0]["distance_m"] == pytest.approx(0.2)
    assert ev["people_in_view"] == 1 and ev["fn_in_view"] == 0 and ev["recall_in_view"] == 1.0
    still = detection_evaluation(_data([(5.0, 5.2, 0.0, 0.0, 0.9)], (0.0,), [a]))
    assert still["tp"] == 0 and still["fp"] == 1  # against the unmoved truth it is 5.2 m off


def test_figure14_plot(tmp_path):
    data = _data([(2.0, 0.0, 0.5, 0.0, 0.8), (4.0, 10.0, 0.0, 0.0, 0.9)])
    t, eta = np.linspace(0, 10, 11), np.linspace(0, 0.5, 11)
    ev = detection_evaluation(data, t, eta)
    assert (ev["tp"], ev["people"]) == (2, 3)
    fig = plot_figure14(ev, t, eta, 0.0, 10.0, tmp_path / "figure14.png")
    assert (tmp_path / "figure14.png").stat().st_size > 10_000
    lines = {line.get_label(): line for line in fig.axes[0].get_lines()}
    predicted = lines["predicted \u03b7(t) (eq. 4)"]
    np.testing.assert_allclose(predicted.get_xdata(), t)
    np.testing.assert_allclose(predicted.get_ydata(), eta)
    # the detected fraction: a step from 0 at each first detection (2 s: 1 of 3, 4 s: 2 of 3) to the end
    step = lines["people detected by YOLO (2 of 3)"]
    np.testing.assert_allclose(step.get_xdata(), [0.0, 2.0, 4.0, 10.0])
    np.testing.assert_allclose(step.get_ydata(), [0.0, 1 / 3, 2 / 3, 2 / 3])
    np.testing.assert_allclose(lines["first detection of a person"].get_ydata(), [1 / 3, 2 / 3])
    assert fig.axes[0].get_ylim()[1] == pytest.approx(1.15 * 2 / 3)
