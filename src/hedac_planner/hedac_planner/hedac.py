"""HEDAC potential field (paper eqs. 5-6), solved fast on a fixed cell-centred grid.

The potential ``u`` solves

    alpha * laplace(u) = beta * u - m      in the domain,
    du/dn = 0                               on its boundary,

with ``m`` the density of the still-undetected target probability. Discretisation:
5-point finite differences on the cells of a :class:`~sar_common.grid.GridSpec` that
belong to the domain (``domain_mask``). A face between a domain cell and a cell outside
the domain (or the grid edge) carries no flux, which is the discrete Neumann condition,
so the system is ``(beta I + alpha/h^2 G) u = m`` with ``G`` the graph Laplacian of the
domain cells: symmetric positive definite for ``beta > 0``. Summing its rows gives the
discrete integral relation ``beta * sum(u) = sum(m)``.

Parameters
----------
``alpha`` [m^2] and ``beta`` [1] act only through the *diffusion length*
``L = sqrt(alpha / beta)``: ``u`` is ``m / beta`` smoothed over about ``L`` (the free-space
Green's function decays like ``exp(-r / L)``). A UAV climbs ``grad u``, so it is pulled
toward undetected probability within a few ``L`` and ignores detail finer than ``L``.
``L`` of the order of the camera footprint gives tight, lawnmower-like sweeping of the
nearest undetected mass; a few hundred metres makes the UAV favour large regions
first. ``beta`` alone only rescales ``u`` (and hence its gradient), never the
direction. With ``beta = 1`` the potential has the units of ``m`` and the same integral.

Defaults (:data:`DEFAULT_ALPHA` = 1e4 m^2, :data:`DEFAULT_BETA` = 1): ``L = 100 m`` for
the default scenario (a 2-2.5 km flight area, 10 m planning cells, one Matrice 210 at
10 m/s whose X5S footprint at 55 m is 70 m x 39 m). ``L`` has to stay several cells long
(smooth gradient at the planning resolution) and well under the domain size (or the
zone structure is washed out). ``bench/bench_hedac.py --tune`` flies a simplified closed
loop on the default scenario's flight area and prior (an image every 2 s removing 80 % of
m in a disc of the footprint's area, the turning law of :mod:`hedac_planner.route`,
1500 s) and gave eta(1000 s) / eta(1500 s) = 0.306 / 0.489 for L = 50 m, 0.377 / 0.523
for 100 m, 0.362 / 0.509 for 150 m, 0.364 / 0.504 for 200 m, 0.352 / 0.498 for 300 m and
0.351 / 0.493 for 500 m (lawnmower at 20 % side overlap: 0.228 / 0.392). The optimum is
flat between about 1.5 and 4 footprints; 100 m was best.

Solvers (the operator is constant: set up once, reused on every step)
----------------------------------------------------------------------
- ``"dct"``: the domain is a full rectangle (the whole grid, or an all-true bounding box
  of the mask). The DCT-II diagonalises the Neumann 5-point Laplacian exactly, with
  eigenvalues ``(2 - 2 cos(pi k / n)) / h^2`` per axis, so a solve is one forward and one
  inverse 2-D DCT, equal to the sparse direct solve to round-off (~1e-14 relative).
- ``"splu"``: irregular domains (polygon flight area, no-fly holes). The sparse matrix is
  assembled and LU-factored once (SuperLU, ``MMD_AT_PLUS_A`` ordering, which halved the
  fill of the default COLAMD on these symmetric grid matrices); each solve is two
  triangular solves.
- ``"pcg"``: conjugate gradients preconditioned with the DCT solve of the bounding
  rectangle, warm-started from the previous ``u``: no factorisation and little memory,
  but two 2-D DCTs per iteration, and 14 iterations cold / 9-11 warm at L / h = 10.

Measured (``bench/bench_hedac.py``, two runs on 2 cores shared with other jobs, so
ranges; L = 100 m, h = 10 m). Rectangles of 500^2 / 1000^2 cells: DCT 6 ms / 23-60 ms
per solve; SuperLU factor 1.4-1.9 s / 11-19 s, then 30-53 ms / 140-170 ms per solve;
``spsolve`` on every step 2.1-2.7 s / 25-39 s. Irregular domains (ellipse with two holes)
of 141 k / 563 k cells: SuperLU factor 0.8-1.4 s / 10-12 s, then 19-29 ms / 130-210 ms
per solve (1.4 GB peak measured at 628 k cells); PCG 0.6-0.8 s / 1.5-3.1 s per solve;
``spsolve`` 1.2-2.1 s / 9.6-13.6 s. So ``"auto"`` picks ``dct`` for rectangles, ``splu`` for masks
up to :data:`SPLU_MAX_CELLS` cells (memory of the factor) and ``pcg`` beyond. The default
scenario's planning grid (about 180 x 180 cells, 21 k in the flight area) factors in
about 0.1 s and solves in 1-3 ms.
"""
from __future__ import annotations

import math

from typing import Callable

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.fft import dctn, idctn

from sar_common.grid import GridSpec

# Diffusion length L = sqrt(alpha / beta) = 100 m, see the module docstring.
DEFAULT_BETA = 1.0
DEFAULT_ALPHA = 100.0**2 * DEFAULT_BETA

METHODS = ("auto", "dct", "splu", "pcg")
# Above this many domain cells the LU factor would need more than about 2.5 GB.
SPLU_MAX_CELLS = 1_200_000


def _check_positive(name: str, value: float) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"HEDAC {name} must be a number, got {value!r}") from exc
    if not np.isfinite(value) or value <= 0.0:
        raise ValueError(f"HEDAC {name} must be finite and > 0, got {value}")
    return value


def neumann_eigenvalues(n: int, h: float) -> np.ndarray:
    """Eigenvalues of the 1-D cell-centred Neumann second difference (negated), DCT-II order."""
    return (2.0 - 2.0 * np.cos(np.pi * np.arange(n) / n)) / (h * h)


def neumann_laplacian(mask: np.ndarray) -> sp.csr_matrix:
    """Graph Laplacian ``G`` (unit edge weights) of the True cells of a 2-D mask, 4-neighbour.

    Rows/columns follow ``np.flatnonzero(mask)``. ``-G / h^2`` is the 5-point Laplacian with
    zero flux across every face that leaves the mask.
    """
    index = np.full(mask.shape, -1, dtype=np.int64)
    index[mask] = np.arange(int(mask.sum()))
    east = mask[:, :-1] & mask[:, 1:]
    north = mask[:-1, :] & mask[1:, :]
    i = np.concatenate([index[:, :-1][east], index[:-1, :][north]])
    j = np.concatenate([index[:, 1:][east], index[1:, :][north]])
    n = int(mask.sum())
    adjacency = sp.coo_matrix((np.ones(i.size), (i, j)), shape=(n, n)).tocsr()
    adjacency = adjacency + adjacency.T
    degree = np.asarray(adjacency.sum(axis=1)).ravel()
    return (sp.diags(degree) - adjacency).tocsr()


class HedacSolver:
    """Solves eq. (5)-(6) for a fixed grid and domain; ``solve`` is cheap and repeatable."""

    def __init__(
        self,
        grid: GridSpec,
        alpha: float = DEFAULT_ALPHA,
        beta: float = DEFAULT_BETA,
        domain_mask: np.ndarray | None = None,
        method: str = "auto",
        cg_rtol: float = 1e-10,
        cg_maxiter: int = 500,
    ) -> None:
        if not isinstance(grid, GridSpec):
            raise ValueError(f"HEDAC grid must be a GridSpec, got {type(grid).__name__}")
        self.grid = grid
        self.alpha = _check_positive("alpha", alpha)
        self.beta = _check_positive("beta", beta)
        self.cg_rtol = _check_positive("cg_rtol", cg_rtol)
        if int(cg_maxiter) < 1:
            raise ValueError(f"HEDAC cg_maxiter must be >= 1, got {cg_maxiter}")
        self.cg_maxiter = int(cg_maxiter)
        if method not in METHODS:
            raise ValueError(f"HEDAC method must be one of {METHODS}, got {method!r}")

        if domain_mask is None:
            mask = np.ones(grid.shape, dtype=bool)
        else:
            mask = np.asarray(domain_mask)
            if mask.shape != grid.shape:
                raise ValueError(f"HEDAC domain mask shape {mask.shape} != grid shape {grid.shape}")
            if mask.dtype != bool:
                raise ValueError(f"HEDAC domain mask must be a bool array, got dtype {mask.dtype}")
            mask = mask.copy()
        if not mask.any():
            raise ValueError("HEDAC domain mask has no cell inside the domain")
        self.mask = mask
        self.mask.setflags(write=False)
        # cell_of_point's constants, looked up once (a route asks for hundreds of points)
        self._point_geometry = (*grid.extent, grid.resolution, grid.height - 1, grid.width - 1)

        # Work on the bounding box of the domain: cells outside it never enter the system.
        rows = np.flatnonzero(mask.any(axis=1))
        cols = np.flatnonzero(mask.any(axis=0))
        self._box = (slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 1))
        self._box_mask = mask[self._box]
        rectangle = bool(self._box_mask.all())
        n_cells = int(mask.sum())

        if method == "auto":
            method = "dct" if rectangle else ("splu" if n_cells <= SPLU_MAX_CELLS else "pcg")
        if method == "dct" and not rectangle:
            raise ValueError("HEDAC method 'dct' needs a rectangular domain (mask all true in its bounding box)")
        self.method = method
        self.iterations = 0  # PCG iterations of the last solve (0 for direct methods)

        h = grid.resolution
        box_h, box_w = self._box_mask.shape
        if method in ("dct", "pcg"):
            self._dct_denominator = self.beta + self.alpha * (
                neumann_eigenvalues(box_h, h)[:, None] + neumann_eigenvalues(box_w, h)[None, :]
            )
        if method in ("splu", "pcg"):
            G = neumann_laplacian(self._box_mask)
            self._matrix = (sp.identity(n_cells, format="csr") * self.beta + G * (self.alpha / (h * h))).tocsc()
        if method == "splu":
            self._lu = spla.splu(self._matrix, permc_spec="MMD_AT_PLUS_A")
        self._previous: np.ndarray | None = None  # PCG warm start (domain-cell vector)

    @property
    def diffusion_length(self) -> float:
        """L = sqrt(alpha / beta) [m]: the distance over which m is smoothed."""
        return float(np.sqrt(self.alpha / self.beta))

    # --- solving --------------------------------------------------------------
    def _dct_solve(self, rhs_box: np.ndarray) -> np.ndarray:
        return idctn(dctn(rhs_box, type=2, norm="ortho") / self._dct_denominator, type=2, norm="ortho")

    def _pcg(self, b: np.ndarray) -> np.ndarray:
        box_mask = self._box_mask
        work = np.zeros(box_mask.shape)  # stays zero outside the domain

        def precondition(r: np.ndarray) -> np.ndarray:
            work[box_mask] = r
            return self._dct_solve(work)[box_mask]

        A = self._matrix
        x = self._previous.copy() if self._previous is not None else precondition(b)
        r = b - A @ x
        b_norm = np.linalg.norm(b)
        if b_norm == 0.0:
            self.iterations = 0
            return np.zeros_like(b)
        z = precondition(r)
        p = z.copy()
        rz = r @ z
        k = 0
        while np.linalg.norm(r) > self.cg_rtol * b_norm:
            if k >= self.cg_maxiter:
                raise RuntimeError(
                    f"HEDAC PCG did not reach rtol {self.cg_rtol} in {self.cg_maxiter} iterations "
                    f"(residual {np.linalg.norm(r) / b_norm:.2e})"
                )
            Ap = A @ p
            step = rz / (p @ Ap)
            x += step * p
            r -= step * Ap
            z = precondition(r)
            rz_new = r @ z
            p = z + (rz_new / rz) * p
            rz = rz_new
            k += 1
        self.iterations = k
        return x

    def solve(self, m: np.ndarray) -> np.ndarray:
        """Potential u (float64, grid shape, NaN outside the domain) for the density m.

        NaN cells of ``m`` and cells outside the domain count as zero density; infinite
        values are refused.
        """
        m = np.asarray(m, dtype=np.float64)
        if m.shape != self.grid.shape:
            raise ValueError(f"HEDAC density shape {m.shape} != grid shape {self.grid.shape}")
        if np.isinf(m).any():
            raise ValueError("HEDAC density contains infinite values")
        u = np.full(self.grid.shape, np.nan)
        m_box = m[self._box]
        if self.method == "dct":
            u[self._box] = self._dct_solve(np.where(np.isfinite(m_box), m_box, 0.0))
            return u
        b = m_box[self._box_mask]
        b[~np.isfinite(b)] = 0.0
        if self.method == "splu":
            x = self._lu.solve(b)
        else:
            x = self._pcg(b)
            self._previous = x.copy()
        u_box = u[self._box]  # a view: fills u
        u_box[self._box_mask] = x
        return u

    # --- gradient ---------------------------------------------------------------
    def _gradient_cells(self, u: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Central differences at cells, with a neighbour outside the domain replaced by a
        ghost equal to the cell itself (zero flux across that face)."""
        height, width = self.grid.shape
        mask = self.mask
        centre = u[rows, cols]

        def neighbour(dr: int, dc: int) -> np.ndarray:
            r = rows + dr
            c = cols + dc
            inside = (r >= 0) & (r < height) & (c >= 0) & (c < width)
            rc = np.clip(r, 0, height - 1)
            cc = np.clip(c, 0, width - 1)
            ok = inside & mask[rc, cc]
            return np.where(ok, u[rc, cc], centre)

        two_h = 2.0 * self.grid.resolution
        gx = (neighbour(0, 1) - neighbour(0, -1)) / two_h
        gy = (neighbour(1, 0) - neighbour(-1, 0)) / two_h
        return gx, gy

    def _check_u(self, u: np.ndarray) -> np.ndarray:
        u = np.asarray(u, dtype=np.float64)
        if u.shape != self.grid.shape:
            raise ValueError(f"HEDAC potential shape {u.shape} != grid shape {self.grid.shape}")
        return u

    def gradient(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(du/dx, du/dy) at every cell centre [units of u per m]; NaN outside the domain."""
        u = self._check_u(u)
        mask = self.mask
        # The same central differences and ghost rule as _gradient_cells, with whole-array
        # slices instead of index arrays (every epoch needs the whole field).
        east, west, north, south = u.copy(), u.copy(), u.copy(), u.copy()
        east[:, :-1] = np.where(mask[:, 1:], u[:, 1:], u[:, :-1])
        west[:, 1:] = np.where(mask[:, :-1], u[:, :-1], u[:, 1:])
        north[:-1, :] = np.where(mask[1:, :], u[1:, :], u[:-1, :])
        south[1:, :] = np.where(mask[:-1, :], u[:-1, :], u[1:, :])
        two_h = 2.0 * self.grid.resolution
        with np.errstate(invalid="ignore"):
            gx = np.where(mask, (east - west) / two_h, np.nan)
            gy = np.where(mask, (north - south) / two_h, np.nan)
        return gx, gy

    def gradient_at(self, u: np.ndarray, x: np.ndarray | float, y: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """Bilinear interpolation of the cell gradients at points (x, y) [m].

        Only the domain cells among the four surrounding cell centres are used (weights
        renormalised), so values never leak across a no-flux boundary. Points off the grid
        are clamped to its edge; a point with no domain cell (of non-zero weight) around it
        gets NaN. Computes the gradient of the few cells involved only.
        """
        u = self._check_u(u)
        return self._bilinear(x, y, lambda rows, cols: self._gradient_cells(u, rows, cols))

    def _bilinear(
        self,
        x: np.ndarray | float,
        y: np.ndarray | float,
        cell_gradient: Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]],
    ) -> tuple[np.ndarray, np.ndarray]:
        height, width = self.grid.shape
        row, col = self.grid.fractional_index(x, y)
        row = np.clip(np.atleast_1d(row), 0.0, height - 1.0)
        col = np.clip(np.atleast_1d(col), 0.0, width - 1.0)
        r0 = np.floor(row).astype(int)
        c0 = np.floor(col).astype(int)
        fr = row - r0
        fc = col - c0
        # The four corners at once: (4, n) index and weight arrays.
        rows = np.minimum(np.stack([r0, r0, r0 + 1, r0 + 1]), height - 1)
        cols = np.minimum(np.stack([c0, c0 + 1, c0, c0 + 1]), width - 1)
        weights = np.stack([(1 - fr) * (1 - fc), (1 - fr) * fc, fr * (1 - fc), fr * fc])
        weights = np.where(self.mask[rows, cols], weights, 0.0)
        gx, gy = cell_gradient(rows.ravel(), cols.ravel())
        gx = np.where(weights > 0, gx.reshape(rows.shape), 0.0)
        gy = np.where(weights > 0, gy.reshape(rows.shape), 0.0)
        weight_sum = weights.sum(axis=0)
        with np.errstate(invalid="ignore", divide="ignore"):
            gx_out = np.where(weight_sum > 0, (weights * gx).sum(axis=0) / weight_sum, np.nan)
            gy_out = np.where(weight_sum > 0, (weights * gy).sum(axis=0) / weight_sum, np.nan)
        if np.ndim(x) == 0 and np.ndim(y) == 0:
            return gx_out[0], gy_out[0]
        return gx_out, gy_out

    def inside(self, x: np.ndarray | float, y: np.ndarray | float) -> np.ndarray:
        """Whether points lie on the grid in a domain cell (the cell containing them)."""
        if isinstance(x, float) and isinstance(y, float):
            return self._inside_point(x, y)  # the route asks point by point: no numpy overhead
        rows, cols = self.grid.cell_index(x, y)
        return self.grid.contains(x, y) & self.mask[rows, cols]

    def _inside_point(self, x: float, y: float) -> bool:
        """:meth:`inside` of one point."""
        cell = self.cell_of_point(x, y)
        return cell is not None and self.mask.item(cell)

    def cell_of_point(self, x: float, y: float) -> tuple[int, int] | None:
        """(row, col) of the cell holding one point, with the same arithmetic as
        GridSpec.cell_index; None off the grid."""
        x_min, x_max, y_min, y_max, resolution, last_row, last_col = self._point_geometry
        if not (x_min <= x <= x_max and y_min <= y <= y_max):
            return None
        row = min(max(math.floor((y - y_min) / resolution - 0.5 + 0.5), 0), last_row)
        col = min(max(math.floor((x - x_min) / resolution - 0.5 + 0.5), 0), last_col)
        return row, col

    def gradient_function(self, u: np.ndarray) -> Callable[[float, float], tuple[float, float]]:
        """``(x, y) -> (du/dx, du/dy)`` for :func:`hedac_planner.route.predict_route`: the
        same values as :meth:`gradient_at`, from the gradient field computed once."""
        gx_field, gy_field = self.gradient(u)
        # The route steps one point at a time: the same arithmetic as _bilinear on Python
        # floats (ndarray.item) costs a few microseconds a call instead of hundreds.
        gx_item, gy_item, mask_item = gx_field.item, gy_field.item, self.mask.item
        height, width = self.grid.shape
        x0, y0, res = self.grid.origin_x, self.grid.origin_y, self.grid.resolution
        floor = math.floor

        def fn(x: float, y: float) -> tuple[float, float]:
            row = min(max((float(y) - y0) / res - 0.5, 0.0), height - 1.0)
            col = min(max((float(x) - x0) / res - 0.5, 0.0), width - 1.0)
            r0, c0 = floor(row), floor(col)
            fr, fc = row - r0, col - c0
            r1, c1 = min(r0 + 1, height - 1), min(c0 + 1, width - 1)
            weight_sum = sum_x = sum_y = 0.0
            for r, c, w in ((r0, c0, (1 - fr) * (1 - fc)), (r0, c1, (1 - fr) * fc),
                            (r1, c0, fr * (1 - fc)), (r1, c1, fr * fc)):
                if not mask_item(r, c):
                    w = 0.0
                weight_sum += w
                if w > 0:
                    sum_x += w * gx_item(r, c)
                    sum_y += w * gy_item(r, c)
            if weight_sum > 0:
                return sum_x / weight_sum, sum_y / weight_sum
            return math.nan, math.nan

        return fn


class Resampler:
    """Area-weighted (conservative) average of NaN-masked fields from one grid onto another.

    A target cell gets the mean of the source values over its area (NaN source cells
    left out) when at least ``min_fraction`` of its area lies on valid source cells, NaN
    otherwise. Any resolution ratio and alignment; the overlap weights are built once.
    """

    def __init__(self, source: GridSpec, target: GridSpec, min_fraction: float = 0.5) -> None:
        self.source = source
        self.target = target
        self.min_fraction = float(min_fraction)
        self._wx = self._overlap(source.origin_x, source.resolution, source.width, target.origin_x, target.resolution, target.width)
        self._wy = self._overlap(source.origin_y, source.resolution, source.height, target.origin_y, target.resolution, target.height)

    @staticmethod
    def _overlap(src_origin: float, src_res: float, n_src: int, dst_origin: float, dst_res: float, n_dst: int) -> sp.csr_matrix:
        """Overlap length of each (target, source) pair of 1-D cells."""
        src_edges = src_origin + src_res * np.arange(n_src + 1)
        dst_edges = dst_origin + dst_res * np.arange(n_dst + 1)
        first = np.searchsorted(src_edges, dst_edges[:-1], side="right") - 1
        last = np.searchsorted(src_edges, dst_edges[1:], side="left")
        rows, cols, data = [], [], []
        for d in range(n_dst):
            for s in range(max(first[d], 0), min(last[d], n_src)):
                length = min(dst_edges[d + 1], src_edges[s + 1]) - max(dst_edges[d], src_edges[s])
                if length > 0:
                    rows.append(d)
                    cols.append(s)
                    data.append(length)
        return sp.csr_matrix((data, (rows, cols)), shape=(n_dst, n_src))

    def _apply(self, values: np.ndarray) -> np.ndarray:
        return self._wy @ (self._wx @ values.T).T

    def __call__(self, values: np.ndarray) -> np.ndarray:
        values = np.asarray(values, dtype=np.float64)
        if values.shape != self.source.shape:
            raise ValueError(f"resample: array shape {values.shape} != source grid {self.source.shape}")
        valid = np.isfinite(values)
        mass = self._apply(np.where(valid, values, 0.0))
        valid_area = self._apply(valid.astype(np.float64))
        with np.errstate(invalid="ignore", divide="ignore"):
            out = mass / valid_area
        out[~(valid_area >= self.min_fraction * self.target.cell_area * (1 - 1e-9))] = np.nan
        return out
