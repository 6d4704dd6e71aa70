"""The coverage model against a detector that fires with exactly the modelled recall.

The default mission (image-free, so the paper's Table 1) flies 600 s in the in-process
core loop (same eta as the DDS graph at every capture). N people are drawn from the prior
(seeded); at every capture each is found with the recall at its own slant-range GSD if in
the FOV and in line of sight (coverage_tracker.simulated_detector), independently per image.
Under the model's assumptions the number found is Binomial(N, eta): it must lie in the
95 % interval of the predicted eta. The literal eq. 2 (paper_eq2) on the same captures
predicts less, outside that interval.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from coverage_tracker.coverage import PAPER_EQ2, CoverageState
from coverage_tracker.recall import RecallTable, paper_table_path
from coverage_tracker.sensing import sense
from coverage_tracker.simulated_detector import person_detection_probability, sample_people
from sar_mission.core_loop import run_core_loop, search_world
from sar_mission.mission_config import default_mission_path, load_mission, sensing_model

PEOPLE = 4000
DURATION_S = 600.0
SEED = 20261217


@pytest.mark.timeout(600)
def test_detected_fraction_lies_in_the_interval_of_predicted_eta():
    config = load_mission(default_mission_path())
    assert sensing_model(config)["recall_table"] == str(paper_table_path())
    world = search_world(config)
    grid = world.terrain.grid
    elevation = world.terrain.elevation.astype(np.float32).astype(float)  # as the cores receive it
    prior = world.prior.astype(np.float32).astype(float)
    table = RecallTable.load(paper_table_path())
    rng = np.random.default_rng(SEED)
    people = sample_people(grid, elevation, prior, PEOPLE, rng)
    found = np.zeros(PEOPLE, dtype=bool)
    captures = []

    def on_capture(c) -> None:
        captures.append(c)
        p = person_detection_probability(grid, elevation, people, c.position, c.orientation, c.camera, table)
        found[rng.random(PEOPLE) < p] = True

    result = run_core_loop(config, DURATION_S, on_capture=on_capture)
    assert len(captures) >= DURATION_S / 2.0 - 1
    eta = result.eta
    assert 0.05 < eta < 0.95, eta
    half = 1.96 * math.sqrt(eta * (1 - eta) / PEOPLE)
    fraction = found.mean()
    print(f"600 s: {len(captures)} captures, predicted eta {eta:.4f} +- {half:.4f}, found {fraction:.4f} of {PEOPLE}")
    assert eta - half <= fraction <= eta + half, (fraction, eta, half)

    # the literal eq. 2 on the same captures: a lower eta the simulated detector beats
    eq2 = CoverageState(grid, prior, model=PAPER_EQ2)
    for c in captures:
        s = sense(grid, elevation, c.position, 0.0, c.camera, table, orientation=c.orientation)
        eq2.add_image(c.uav_id, s.rows, s.cols, s.p)
    print(f"paper_eq2 on the same captures: eta {eq2.eta():.4f}")
    assert eq2.eta() < eta - 2 * half, (eq2.eta(), eta)
    assert fraction > eq2.eta() + 1.96 * math.sqrt(eq2.eta() * (1 - eq2.eta()) / PEOPLE)
