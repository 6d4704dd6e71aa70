"""GridSpec's point queries: the scalar fast path gives exactly what the vectorised one gives."""
from __future__ import annotations

import math

import numpy as np
import pytest

from sar_common.grid import GridSpec


@pytest.mark.parametrize("shape", [(50, 70), (1, 5), (5, 1), (2, 2)])
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_sample_bilinear_of_one_point_equals_the_array_result(shape: tuple[int, int], dtype: type) -> None:
    rng = np.random.default_rng(0)
    grid = GridSpec(-100.0, -200.0, 3.5, shape[1], shape[0])
    values = rng.normal(100.0, 30.0, shape).astype(dtype)
    # inside, beyond every edge (clamped), on cell centres and edges
    x = np.concatenate([rng.uniform(-150.0, 200.0, 2000), -100.0 + 1.75 * np.arange(50)])
    y = np.concatenate([rng.uniform(-250.0, 100.0, 2000), -200.0 + 1.75 * np.arange(50)])
    vectorised = grid.sample_bilinear(values, x, y)
    points = [grid.sample_bilinear(values, float(a), float(b)) for a, b in zip(x, y)]
    assert np.array_equal(vectorised, points)
    assert all(isinstance(p, np.float64) for p in points[:10])
    # numpy and int scalars take the same path
    assert grid.sample_bilinear(values, np.float64(x[0]), int(y[0])) == grid.sample_bilinear(values, x[:1], np.trunc(y[:1]))[0]


def test_sample_bilinear_of_one_point_propagates_nan_cells() -> None:
    grid = GridSpec(0.0, 0.0, 1.0, 4, 4)
    values = np.ones((4, 4))
    values[1, 1] = math.nan
    assert math.isnan(grid.sample_bilinear(values, 1.7, 1.2))   # touches the NaN cell
    assert grid.sample_bilinear(values, 3.6, 3.6) == 1.0
    with pytest.raises(ValueError, match="does not match"):
        grid.sample_bilinear(np.ones((3, 4)), 1.0, 1.0)


@pytest.mark.parametrize("shape", [(40, 30), (1, 6), (6, 1), (1, 1)])
def test_sample_bilinear_is_the_textbook_formula_on_any_array_layout(shape: tuple[int, int]) -> None:
    rng = np.random.default_rng(1)
    grid = GridSpec(10.0, -5.0, 2.0, shape[1], shape[0])
    values = np.asfortranarray(rng.normal(0.0, 50.0, shape))  # not C-contiguous
    values[rng.uniform(size=shape) < 0.1] = math.nan
    x, y = rng.uniform(0.0, 10.0 + 2.0 * shape[1] + 10.0, (30, 40)), rng.uniform(-15.0, 2.0 * shape[0] + 5.0, (30, 40))
    row = np.clip((y + 5.0) / 2.0 - 0.5, 0.0, shape[0] - 1.0)
    col = np.clip((x - 10.0) / 2.0 - 0.5, 0.0, shape[1] - 1.0)
    r0 = np.minimum(np.floor(row).astype(int), max(shape[0] - 2, 0))
    c0 = np.minimum(np.floor(col).astype(int), max(shape[1] - 2, 0))
    r1, c1 = np.minimum(r0 + 1, shape[0] - 1), np.minimum(c0 + 1, shape[1] - 1)
    fr, fc = row - r0, col - c0
    expected = (values[r0, c0] * (1 - fr) * (1 - fc) + values[r0, c1] * (1 - fr) * fc
                + values[r1, c0] * fr * (1 - fc) + values[r1, c1] * fr * fc)
    assert np.array_equal(grid.sample_bilinear(values, x, y), expected, equal_nan=True)


def test_sample_bilinear_refuses_nan_coordinates() -> None:
    grid = GridSpec(0.0, 0.0, 1.0, 4, 4)
    with pytest.raises(IndexError, match="non-finite point coordinates"):
        grid.sample_bilinear(np.ones((4, 4)), np.array([1.0, math.nan]), np.array([1.0, 1.0]))
