"""CoverageState: eqs. (2)-(4) with discrete images, per-UAV figures, checkpoints, Monte Carlo check."""
import math

import numpy as np
import pytest

from sar_common.grid import GridSpec
from sar_common.presets import camera_spec

from coverage_tracker import sensing
from coverage_tracker.coverage import PAPER_EQ2, CheckpointError, CoverageState
from coverage_tracker.recall import RecallTable, paper_table_path

TABLE = RecallTable.load(paper_table_path())
X5S = camera_spec("zenmuse_x5s")


def _scenario(res=2.0, n=150, seed=0):
    """A synthetic hilly terrain and a two-zone prior (NaN outside the domain, 0 between zones)."""
    grid = GridSpec(-n * res / 2, -n * res / 2, res, n, n)
    x, y = grid.meshgrid()
    elev = 25 * np.sin(x / 31.0) * np.cos(y / 19.0) + 8 * np.cos((x + y) / 11.0)
    prior = np.zeros(grid.shape)
    prior[(np.abs(x + 40) < 50) & (np.abs(y) < 60)] = 2.0
    prior[np.hypot(x - 60, y - 30) < 35] = 5.0
    prior[np.hypot(x, y) > 0.48 * n * res] = np.nan
    return grid, elev, prior


def _full(grid, rows, cols, window):
    out = np.zeros(grid.shape)
    out[rows, cols] = window
    return out


def test_coverage_prior_normalised_and_validated():
    grid, _, prior = _scenario()
    state = CoverageState(grid, prior)
    dom = np.isfinite(prior)
    assert state.prior_mass == pytest.approx(np.nansum(prior) * grid.cell_area)
    assert state.m0[dom].sum() * grid.cell_area == pytest.approx(1.0, abs=1e-12)
    assert state.eta() == pytest.approx(0.0, abs=1e-12)
    assert np.all(state.undetected()[~dom] == 0)
    bad = prior.copy()
    bad[75, 75] = -1
    with pytest.raises(ValueError, match="negative"):
        CoverageState(grid, bad)
    with pytest.raises(ValueError, match="empty"):
        CoverageState(grid, np.full(grid.shape, np.nan))
    with pytest.raises(ValueError, match="zero"):
        CoverageState(grid, np.where(dom, 0.0, np.nan))


def test_coverage_hovering_eta_closed_form():
    grid, _, prior = _scenario()
    flat = np.zeros(grid.shape)
    state = CoverageState(grid, prior)
    h = 55.0
    cam = (-30.0, 10.0, h)
    rows, cols, pw = sensing.detection_probability(grid, flat, cam, 0.4, X5S, TABLE)
    p = _full(grid, rows, cols, pw)
    m0 = state.m0.copy()
    for n in range(1, 6):
        state.add_image("uav0", rows, cols, pw, stamp=2.0 * n)
        closed = 1.0 - np.sum(m0 * (1.0 - p) ** n) * grid.cell_area
        assert state.eta() == pytest.approx(closed, abs=1e-12)
        np.testing.assert_allclose(state.undetected(), m0 * (1.0 - p) ** n, rtol=1e-12, atol=0)
    assert state.eta() > 0.01
    assert state.uav("uav0").images == 5
    assert state.elapsed() == pytest.approx(8.0)


def test_coverage_paper_eq2_sums_psi_and_is_kept_in_checkpoints(tmp_path):
    grid, _, prior = _scenario()
    flat = np.zeros(grid.shape)
    rows, cols, pw = sensing.detection_probability(grid, flat, (-30.0, 10.0, 55.0), 0.4, X5S, TABLE)
    p = _full(grid, rows, cols, pw)
    eq2 = CoverageState(grid, prior, model=PAPER_EQ2)
    looks = CoverageState(grid, prior)
    for n in range(1, 4):
        eq2.add_image("uav0", rows, cols, pw)
        looks.add_image("uav0", rows, cols, pw)
        np.testing.assert_allclose(eq2.c, n * p, rtol=1e-12, atol=0)  # c = sum of psi (eq. 2)
        assert eq2.eta() == pytest.approx(1.0 - np.sum(eq2.m0 * np.exp(-n * p)) * grid.cell_area, abs=1e-12)
        assert eq2.eta() < looks.eta()  # p < -ln(1 - p) for 0 < p < 1
    eq2.save(tmp_path / "c.npz")
    assert CoverageState.load(tmp_path / "c.npz").model == PAPER_EQ2
    with pytest.raises(ValueError, match="unknown coverage model"):
        CoverageState(grid, prior, model="sum")


def test_coverage_p_one_is_clipped_and_contributions_sum_to_eta():
    grid, elev, prior = _scenario()
    state = CoverageState(grid, prior)
    rows, cols = slice(10, 40), slice(20, 60)
    state.add_image("uav0", rows, cols, np.ones((30, 40)))
    assert np.all(np.isfinite(state.c))
    assert state.c[20, 30] == pytest.approx(-math.log(1e-12), rel=1e-6)
    for k, uav in enumerate(["uav0", "uav1", "uav1", "uav0", "uav2"]):
        r, c, pw = sensing.detection_probability(grid, elev, (-60 + 25 * k, 20 - 10 * k, 70), 0.3 * k, X5S, TABLE)
        state.add_image(uav, r, c, pw)
    total = sum(f.eta_contribution for f in state.uavs.values())
    assert total == pytest.approx(state.eta(), abs=1e-12)
    assert all(f.eta_contribution > 0 for f in state.uavs.values())
    assert state.counters.images_total == 6
    with pytest.raises(ValueError, match="shape"):
        state.add_image("uav0", rows, cols, np.ones((3, 3)))
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        state.add_image("uav0", rows, cols, np.full((30, 40), 1.5))
    with pytest.raises(ValueError, match="non-finite"):
        state.add_image("uav0", rows, cols, np.full((30, 40), np.nan))


def test_coverage_monte_carlo_matches_eta():
    """Targets drawn from m0, each detected with probability p in every image: the detected
    fraction must match eta within its 95 % binomial interval."""
    grid, elev, prior = _scenario()
    state = CoverageState(grid, prior)
    images = []
    for k in range(12):
        cam = (-90 + 15 * k, -40 + 9 * k, 45 + 3 * k)
        cam = (cam[0], cam[1], float(grid.sample_bilinear(elev, cam[0], cam[1])) + cam[2])
        r, c, pw = sensing.detection_probability(grid, elev, cam, 0.5 + 0.1 * k, X5S, TABLE)
        state.add_image("uav0", r, c, pw)
        images.append(_full(grid, r, c, pw))
    eta = state.eta()
    rng = np.random.default_rng(1)
    n = 40000
    weights = state.m0.ravel() * grid.cell_area
    cells = rng.choice(weights.size, size=n, p=weights / weights.sum())
    detected = np.zeros(n, dtype=bool)
    for p in images:
        detected |= rng.random(n) < p.ravel()[cells]
    frac = detected.mean()
    half = 1.96 * math.sqrt(eta * (1 - eta) / n)
    assert 0.1 < eta < 0.9
    assert abs(frac - eta) <= half, (frac, eta, half)
    # The same draw rejects the naive sum of probabilities (c += p), which over-counts overlaps.
    naive = 1 - np.sum(state.m0 * np.exp(-sum(images))) * grid.cell_area
    assert abs(frac - naive) > half


def test_coverage_checkpoint_round_trip(tmp_path):
    grid, elev, prior = _scenario()
    state = CoverageState(grid, prior, run_id="mission-7")
    for k in range(3):
        r, c, pw = sensing.detection_probability(grid, elev, (-40 + 30 * k, 0, 70), 0.2, X5S, TABLE)
        state.add_image("uav%d" % (k % 2), r, c, pw, stamp=10.0 + k)
    state.uav("uav0").distance_flown = 123.5
    state.uav("uav1").last_sequence = 7
    state.counters.rejected = 2
    state.invalidate("lost 3 images")
    path = tmp_path / "sub" / "ckpt.npz"
    state.save(path)
    loaded = CoverageState.load(path)
    assert loaded.run_id == "mission-7"
    assert loaded.grid == grid
    assert loaded.valid is False and loaded.invalid_reason == "lost 3 images"
    np.testing.assert_array_equal(loaded.c, state.c)
    np.testing.assert_array_equal(loaded.m0, state.m0)
    np.testing.assert_array_equal(loaded.undetected(), state.undetected())
    assert loaded.eta() == state.eta()
    assert loaded.counters == state.counters
    assert repr(loaded.uavs) == repr(state.uavs)  # repr: the NaN figures compare equal
    assert loaded.matches(grid, prior)
    assert not loaded.matches(grid, np.where(np.isfinite(prior), 1.0, np.nan))
    # Both continue identically.
    r, c, pw = sensing.detection_probability(grid, elev, (20, 20, 60), 1.0, X5S, TABLE)
    state.add_image("uav1", r, c, pw)
    loaded.add_image("uav1", r, c, pw)
    assert loaded.eta() == state.eta()
    (tmp_path / "junk.npz").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError):
        CoverageState.load(tmp_path / "junk.npz")
    with pytest.raises(CheckpointError):
        CoverageState.load(tmp_path / "missing.npz")
