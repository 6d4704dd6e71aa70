"""HEDAC potential (eqs. 5-6): against an independent sparse solve, Neumann integral
relation, gradient direction, resampling, and refusal of bad parameters."""
from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.ndimage import distance_transform_edt

from hedac_planner.hedac import DEFAULT_ALPHA, DEFAULT_BETA, HedacSolver, Resampler
from sar_common.grid import GridSpec


def reference_solve(mask: np.ndarray, h: float, alpha: float, beta: float, m: np.ndarray) -> np.ndarray:
    """Independent assembly: loop over cells, one row per domain cell, Neumann faces dropped."""
    rows, cols = np.nonzero(mask)
    number = {(r, c): k for k, (r, c) in enumerate(zip(rows, cols))}
    A = sp.lil_matrix((len(rows), len(rows)))
    for k, (r, c) in enumerate(zip(rows, cols)):
        A[k, k] = beta
        for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            j = number.get((r + dr, c + dc))
            if j is not None:  # a face inside the domain: flux alpha (u_j - u_k) / h^2
                A[k, k] += alpha / h**2
                A[k, j] -= alpha / h**2
    u = np.full(mask.shape, np.nan)
    u[mask] = spla.spsolve(A.tocsc(), np.nan_to_num(m[mask]))
    return u


def holed_mask(height: int, width: int) -> np.ndarray:
    """An elliptic flight area with a square no-fly hole and a round one."""
    y, x = np.mgrid[0:height, 0:width]
    cy, cx = (height - 1) / 2, (width - 1) / 2
    mask = ((x - cx) / (0.48 * width)) ** 2 + ((y - cy) / (0.48 * height)) ** 2 < 1.0
    mask[height // 3 : height // 3 + 5, width // 4 : width // 4 + 7] = False
    mask &= (x - 0.65 * width) ** 2 + (y - 0.6 * height) ** 2 > (0.1 * height) ** 2
    return mask


GRID = GridSpec(origin_x=-300.0, origin_y=100.0, resolution=10.0, width=52, height=37)
ALPHA, BETA = 60.0**2, 1.0


@pytest.fixture(scope="module")
def density() -> np.ndarray:
    rng = np.random.default_rng(7)
    return rng.random(GRID.shape)


@pytest.mark.parametrize("method", ["dct", "splu", "pcg", "auto"])
def test_rectangle_matches_sparse_solve(density, method):
    solver = HedacSolver(GRID, ALPHA, BETA, None, method=method)
    u = solver.solve(density)
    ref = reference_solve(np.ones(GRID.shape, bool), GRID.resolution, ALPHA, BETA, density)
    err = np.max(np.abs(u - ref)) / np.max(np.abs(ref))
    assert err < 1e-8, f"{method}: max relative error {err:.2e}"
    if method == "auto":
        assert solver.method == "dct"


@pytest.mark.parametrize("method", ["splu", "pcg", "auto"])
def test_irregular_domain_with_holes_matches_sparse_solve(density, method):
    mask = holed_mask(*GRID.shape)
    solver = HedacSolver(GRID, ALPHA, BETA, mask, method=method)
    m = density.copy()
    m[~mask] = 5.0          # outside values must be ignored
    m[3, 20] = np.nan       # NaN in the domain counts as zero
    u = solver.solve(m)
    ref = reference_solve(mask, GRID.resolution, ALPHA, BETA, np.where(mask, m, np.nan))
    assert np.array_equal(np.isnan(u), ~mask)
    err = np.nanmax(np.abs(u - ref)) / np.nanmax(np.abs(ref))
    tolerance = 1e-8 if solver.method != "pcg" else 1e-7  # pcg stops at relative residual 1e-10
    assert err < tolerance, f"{method}: max relative error {err:.2e}"
    if method == "auto":
        assert solver.method == "splu"


def test_masked_rectangle_inside_grid_uses_dct(density):
    mask = np.zeros(GRID.shape, bool)
    mask[5:30, 8:40] = True
    solver = HedacSolver(GRID, ALPHA, BETA, mask)
    assert solver.method == "dct"
    u = solver.solve(density)
    ref = reference_solve(mask, GRID.resolution, ALPHA, BETA, np.where(mask, density, np.nan))
    assert np.nanmax(np.abs(u - ref)) / np.nanmax(np.abs(ref)) < 1e-10


@pytest.mark.parametrize("mask", [None, "holed"])
def test_zero_flux_integral_relation(density, mask):
    """Summing the discrete equations, the fluxes cancel: beta * sum(u) = sum(m)."""
    mask = holed_mask(*GRID.shape) if mask == "holed" else None
    solver = HedacSolver(GRID, ALPHA, 2.5, mask)
    m = density if mask is None else np.where(mask, density, np.nan)
    u = solver.solve(m)
    assert math.isclose(2.5 * np.nansum(u), np.nansum(m), rel_tol=1e-10)


def test_pcg_warm_start_is_faster_and_same(density):
    mask = holed_mask(*GRID.shape)
    pcg = HedacSolver(GRID, ALPHA, BETA, mask, method="pcg")
    direct = HedacSolver(GRID, ALPHA, BETA, mask, method="splu")
    pcg.solve(density)
    cold = pcg.iterations
    m2 = density.copy()
    m2[10:14, 10:14] *= 0.5  # a local change, as one image makes
    u = pcg.solve(m2)
    assert pcg.iterations < cold
    ref = direct.solve(m2)
    assert np.nanmax(np.abs(u - ref)) / np.nanmax(np.abs(ref)) < 1e-7


def gaussian(grid: GridSpec, x0: float, y0: float, sigma: float) -> np.ndarray:
    x, y = grid.meshgrid()
    return np.exp(-((x - x0) ** 2 + (y - y0) ** 2) / (2 * sigma**2))


@pytest.mark.parametrize("mask", [None, "holed"])
def test_gradient_points_toward_blob(mask):
    grid = GridSpec(0.0, 0.0, 10.0, 80, 60)
    mask = holed_mask(*grid.shape) if mask == "holed" else None
    x0, y0 = 420.0, 260.0
    solver = HedacSolver(grid, 80.0**2, 1.0, mask)
    u = solver.solve(gaussian(grid, x0, y0, 40.0))
    gx, gy = solver.gradient(u)
    x, y = grid.meshgrid()
    distance = np.hypot(x0 - x, y0 - y)
    # Walls and holes reflect the blob (no flux): test where the blob is nearer than any.
    padded = np.pad(solver.mask, 1, constant_values=False)
    to_wall = distance_transform_edt(padded)[1:-1, 1:-1] * grid.resolution
    domain = solver.mask & (distance > 30.0) & (distance < to_wall)
    assert domain.sum() > 100
    cos = (gx * (x0 - x) + gy * (y0 - y)) / (np.hypot(gx, gy) * distance)
    assert np.all(cos[domain] > 0.95), f"min cosine {np.min(cos[domain]):.3f}"
    # Bilinear gradient_at between cells agrees with the field and points the same way.
    px, py = 312.3, 377.7
    gpx, gpy = solver.gradient_at(u, px, py)
    assert (gpx * (x0 - px) + gpy * (y0 - py)) / (math.hypot(gpx, gpy) * math.hypot(x0 - px, y0 - py)) > 0.95
    vx, vy = solver.gradient_at(u, x[30, 40], y[30, 40])
    assert math.isclose(vx, gx[30, 40], rel_tol=1e-12) and math.isclose(vy, gy[30, 40], rel_tol=1e-12)


def test_gradient_respects_walls():
    """Next to an excluded cell the difference uses a ghost equal to the cell (no flux)."""
    grid = GridSpec(0.0, 0.0, 1.0, 5, 3)
    mask = np.ones(grid.shape, bool)
    mask[1, 3] = False
    solver = HedacSolver(grid, 1.0, 1.0, mask)
    u = np.arange(15, dtype=float).reshape(3, 5) ** 2
    gx, gy = solver.gradient(u)
    assert gx[1, 2] == pytest.approx((u[1, 2] - u[1, 1]) / 2.0)
    assert gx[1, 0] == pytest.approx((u[1, 1] - u[1, 0]) / 2.0)  # grid edge
    assert gy[0, 3] == pytest.approx((u[0, 3] - u[0, 3]) / 2.0)  # wall above: zero normal
    assert np.isnan(gx[1, 3])
    # gradient_at never uses the excluded cell: right on top of it there is nothing.
    assert np.isnan(solver.gradient_at(u, 3.5, 1.5)[0])


def test_defaults_give_documented_length():
    solver = HedacSolver(GridSpec(0, 0, 10.0, 8, 8), DEFAULT_ALPHA, DEFAULT_BETA)
    assert solver.diffusion_length == pytest.approx(100.0)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"alpha": 0.0}, "alpha must be finite and > 0"),
        ({"alpha": -1.0}, "alpha must be finite and > 0"),
        ({"alpha": float("nan")}, "alpha must be finite and > 0"),
        ({"beta": 0.0}, "beta must be finite and > 0"),
        ({"beta": -2.0}, "beta must be finite and > 0"),
        ({"beta": float("inf")}, "beta must be finite and > 0"),
        ({"beta": "x"}, "beta must be a number"),
        ({"method": "fft"}, "method must be one of"),
        ({"domain_mask": np.zeros((4, 4), bool)}, "shape"),
        ({"domain_mask": np.zeros((6, 5), bool)}, "no cell inside the domain"),
        ({"domain_mask": np.ones((6, 5))}, "bool array"),
        ({"domain_mask": np.eye(6, 5, dtype=bool), "method": "dct"}, "needs a rectangular domain"),
    ],
)
def test_bad_parameters_raise(kwargs, message):
    args = {"grid": GridSpec(0, 0, 1.0, 5, 6), "alpha": 1.0, "beta": 1.0, **kwargs}
    with pytest.raises(ValueError, match=message):
        HedacSolver(**args)


def test_bad_density_raises():
    solver = HedacSolver(GridSpec(0, 0, 1.0, 5, 6), 1.0, 1.0)
    with pytest.raises(ValueError, match="shape"):
        solver.solve(np.zeros((5, 6)))
    with pytest.raises(ValueError, match="infinite"):
        solver.solve(np.full((6, 5), np.inf))


def test_resampler_is_conservative_and_masks():
    fine = GridSpec(0.0, 0.0, 5.0, 40, 30)
    coarse = fine.resampled(10.0)
    rng = np.random.default_rng(3)
    m = rng.random(fine.shape)
    m[:, :7] = np.nan  # 3.5 coarse columns outside: column 3 is half valid
    out = Resampler(fine, coarse)(m)
    assert out.shape == coarse.shape
    assert np.all(np.isnan(out[:, :3])) and np.all(np.isfinite(out[:, 3:]))
    # Column 3 keeps the mean of its valid half; the others are 2x2 block means.
    assert out[0, 3] == pytest.approx(np.mean(m[0:2, 7]))
    assert out[4, 10] == pytest.approx(np.mean(m[8:10, 20:22]))
    # Mass is kept for the fully valid cells.
    assert np.nansum(out[:, 4:]) * coarse.cell_area == pytest.approx(np.sum(m[:, 8:]) * fine.cell_area)
    # Finer target: each small cell copies its big cell.
    back = Resampler(coarse, fine)(out)
    assert back[9, 21] == pytest.approx(out[4, 10])
