"""Coverage ``c``, undetected-target density ``m`` and search accomplishment ``eta`` (eqs. 2-4).

The paper integrates the detection rate over time (eq. 2); with discrete images the
coverage model (``COVERAGE_MODELS``) says what one image adds to ``c``:

- ``independent_looks`` (default): each image ``k`` detects a target in cell ``i`` with
  probability ``p_k,i`` independently of the other images, so ``c += -ln(1 - p)`` and
  ``m = m0 * exp(-c) = m0 * prod_k (1 - p_k)`` exactly; a simulated detector that fires
  with the modelled recall independently per image detects the fraction ``eta`` of the
  people in expectation (tests/coverage/test_coverage_simulated_detector.py).
- ``paper_eq2``: the literal eq. 2 with ``c = sum_k psi_k`` (``c += p``); this equals
  ``-ln(1 - p)`` only to first order in ``p`` and under-counts detections for large ``p``
  (on the same captures it gives a lower eta).

Either way

    m = m0 * exp(-c)                                   (eq. 3)
    eta = 1 - sum_i m_i * cell_area                    (eq. 4, over the search domain)

``m0`` is normalised to integrate to 1 over the domain (the paper's convention); its
original integral is kept in ``prior_mass`` so a badly rasterised prior shows up.
Per-UAV ``eta_contribution`` is the probability mass each image removed at the moment it
was added; the contributions add up to ``eta`` (to float rounding).
"""
from __future__ import annotations

import io
import json
import math
import os
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from sar_common.grid import GridSpec

P_MAX = 1.0 - 1e-12  # keeps -ln(1 - p) finite
CHECKPOINT_VERSION = 1
INDEPENDENT_LOOKS = "independent_looks"
PAPER_EQ2 = "paper_eq2"
COVERAGE_MODELS = (INDEPENDENT_LOOKS, PAPER_EQ2)


def coverage_increment(p: np.ndarray, model: str = INDEPENDENT_LOOKS) -> np.ndarray:
    """What one image with detection probabilities ``p`` adds to ``c`` under ``model``."""
    if model == INDEPENDENT_LOOKS:
        return -np.log1p(-np.minimum(p, P_MAX))
    if model == PAPER_EQ2:
        return np.asarray(p, dtype=float)
    raise ValueError(f"unknown coverage model {model!r}; known: {', '.join(COVERAGE_MODELS)}")


class CheckpointError(ValueError):
    """A checkpoint that cannot be loaded or does not belong to this mission."""


@dataclass
class UavFigures:
    """Per-UAV bookkeeping (``images``/``eta_contribution`` by CoverageState, the rest by the node)."""

    uav_id: str
    images: int = 0                      # captures processed (accounted + rejected)
    eta_contribution: float = 0.0
    distance_flown: float = 0.0          # [m] horizontal
    height_above_terrain: float = math.nan  # [m] at the last image
    gsd: float = math.nan                # [cm/px] nadir GSD of the last image
    footprint_area: float = 0.0          # [m^2] visible ground of the last image
    last_image_stamp: float = math.nan   # [s]
    last_sequence: int = 0               # last capture sequence seen (0 = none)
    last_xy: list[float] | None = None   # last odometry position, for distance_flown

    def move_to(self, x: float, y: float) -> None:
        """The UAV's odometry is at (x, y): add the horizontal leg from the last one."""
        if self.last_xy is not None:
            self.distance_flown += math.hypot(x - self.last_xy[0], y - self.last_xy[1])
        self.last_xy = [float(x), float(y)]


@dataclass
class Counters:
    images_total: int = 0    # captures processed: accounted + rejected
    rejected: int = 0        # malformed captures skipped (counted in images_total, no coverage)
    rejected_odometry: int = 0
    duplicates: int = 0      # captures with an old sequence number
    missed: int = 0          # captures known to be lost (sequence gaps)
    first_image_stamp: float = math.nan  # [s]
    last_image_stamp: float = math.nan   # [s]


class CoverageState:
    """Search state on one grid, shared by several UAVs."""

    def __init__(
        self,
        grid: GridSpec,
        prior: np.ndarray,
        domain: np.ndarray | None = None,
        *,
        run_id: str = "",
        normalize: bool = True,
        model: str = INDEPENDENT_LOOKS,
    ) -> None:
        if model not in COVERAGE_MODELS:
            raise ValueError(f"unknown coverage model {model!r}; known: {', '.join(COVERAGE_MODELS)}")
        prior = np.asarray(prior, dtype=float)
        if prior.shape != grid.shape:
            raise ValueError(f"prior shape {prior.shape} != grid shape {grid.shape}")
        dom = np.isfinite(prior) if domain is None else np.asarray(domain, dtype=bool)
        if dom.shape != grid.shape:
            raise ValueError(f"domain shape {dom.shape} != grid shape {grid.shape}")
        if not np.any(dom):
            raise ValueError("search domain is empty")
        inside = prior[dom]
        if not np.all(np.isfinite(inside)):
            bad = int(np.count_nonzero(~np.isfinite(inside)))
            raise ValueError(f"prior has {bad} non-finite cells inside the domain")
        if np.any(inside < 0):
            raise ValueError(f"prior has {int(np.count_nonzero(inside < 0))} negative cells")
        mass = float(inside.sum()) * grid.cell_area
        if not mass > 0:
            raise ValueError("prior integrates to zero over the domain")
        m0 = np.where(dom, np.nan_to_num(prior, nan=0.0), 0.0)
        if normalize:
            m0 = m0 / mass
        self.grid = grid
        self.domain = dom
        self.m0 = m0
        self.prior_mass = mass
        self.run_id = run_id
        self.model = model
        self.valid = True
        self.invalid_reason = ""
        self.c = np.zeros(grid.shape)
        self._m = m0.copy()
        self.counters = Counters()
        self.uavs: dict[str, UavFigures] = {}

    # ------------------------------------------------------------------ updates
    def uav(self, uav_id: str) -> UavFigures:
        if uav_id not in self.uavs:
            self.uavs[uav_id] = UavFigures(uav_id)
        return self.uavs[uav_id]

    def add_image(
        self, uav_id: str, row_slice: slice, col_slice: slice, p: np.ndarray, stamp: float = math.nan
    ) -> float:
        """Account one image's detection probabilities ``p`` over a window; returns the mass it removed."""
        window = (row_slice, col_slice)
        p = np.asarray(p, dtype=float)
        target_shape = self.c[window].shape
        if p.shape != target_shape:
            raise ValueError(f"p shape {p.shape} != window shape {target_shape}")
        if not np.all(np.isfinite(p)):
            raise ValueError("p contains non-finite values")
        if np.any((p < 0) | (p > 1)):
            raise ValueError("p must lie in [0, 1]")
        removed = 0.0
        if p.size:
            before = self._m[window].sum()
            self.c[window] += coverage_increment(p, self.model)
            self._m[window] = self.m0[window] * np.exp(-self.c[window])
            removed = float(before - self._m[window].sum()) * self.grid.cell_area
        figures = self.uav(uav_id)
        figures.images += 1
        figures.eta_contribution += removed
        self.counters.images_total += 1
        if np.isfinite(stamp):
            figures.last_image_stamp = float(stamp)
            if not np.isfinite(self.counters.first_image_stamp):
                self.counters.first_image_stamp = float(stamp)
            self.counters.last_image_stamp = float(stamp)
        return removed

    def count_rejected(self, uav_id: str) -> None:
        """Count a capture that was processed but unusable (malformed): it adds no coverage.

        It still counts in ``images`` so that the simulator's lockstep acknowledgement
        (images >= captures sent) is not stalled for the rest of the run by one bad message.
        """
        self.uav(uav_id).images += 1
        self.counters.images_total += 1
        self.counters.rejected += 1

    def invalidate(self, reason: str) -> None:
        """Mark the bookkeeping as having lost state for the rest of the run (first reason kept)."""
        if self.valid:
            self.invalid_reason = reason
        self.valid = False

    # ------------------------------------------------------------------ queries
    def undetected(self) -> np.ndarray:
        """m = m0 * exp(-c) (eq. 3), a copy; 0 outside the domain."""
        return self._m.copy()

    def eta(self) -> float:
        """eq. (4) over the domain."""
        return 1.0 - float(self._m.sum()) * self.grid.cell_area

    def elapsed(self, now: float | None = None) -> float:
        """Mission time since the first image [s] (0 before it)."""
        first = self.counters.first_image_stamp
        if not np.isfinite(first):
            return 0.0
        last = self.counters.last_image_stamp if now is None else now
        return max(0.0, float(last) - first)

    # ------------------------------------------------------------------ checkpoint
    def save(self, path: str | Path) -> None:
        """Write a checkpoint atomically (temporary file, then rename)."""
        path = Path(path)
        meta = {
            "version": CHECKPOINT_VERSION,
            "run_id": self.run_id,
            "model": self.model,
            "grid": [self.grid.origin_x, self.grid.origin_y, self.grid.resolution, self.grid.width, self.grid.height],
            "prior_mass": self.prior_mass,
            "valid": self.valid,
            "invalid_reason": self.invalid_reason,
            "counters": asdict(self.counters),
            "uavs": [asdict(f) for f in self.uavs.values()],
        }
        buffer = io.BytesIO()
        # Uncompressed: zlib took ~60 ms of a 400 x 400 grid's ~70 ms save, and a lockstep
        # mission waits for the capture whose accounting writes the checkpoint.
        np.savez(
            buffer,
            meta=np.array(json.dumps(meta)),
            c=self.c,
            m0=self.m0,
            domain=self.domain,
        )
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        with open(tmp, "wb") as handle:
            handle.write(buffer.getvalue())
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)

    @classmethod
    def load(cls, path: str | Path) -> "CoverageState":
        try:
            with np.load(Path(path), allow_pickle=False) as data:
                meta = json.loads(str(data["meta"]))
                c, m0, domain = data["c"], data["m0"], data["domain"]
        except (OSError, KeyError, ValueError) as exc:
            raise CheckpointError(f"cannot read checkpoint {path}: {exc}") from None
        if meta.get("version") != CHECKPOINT_VERSION:
            raise CheckpointError(f"checkpoint {path}: version {meta.get('version')} != {CHECKPOINT_VERSION}")
        ox, oy, res, w, h = meta["grid"]
        grid = GridSpec(float(ox), float(oy), float(res), int(w), int(h))
        if c.shape != grid.shape or m0.shape != grid.shape or domain.shape != grid.shape:
            raise CheckpointError(f"checkpoint {path}: array shapes do not match its grid {grid.shape}")
        state = cls.__new__(cls)
        state.grid = grid
        state.domain = domain.astype(bool)
        state.m0 = m0.astype(float)
        state.prior_mass = float(meta["prior_mass"])
        state.run_id = str(meta["run_id"])
        state.model = str(meta.get("model", INDEPENDENT_LOOKS))  # checkpoints before the choice existed
        state.valid = bool(meta["valid"])
        state.invalid_reason = str(meta["invalid_reason"])
        state.c = c.astype(float)
        state._m = state.m0 * np.exp(-state.c)
        state.counters = Counters(**meta["counters"])
        state.uavs = {f["uav_id"]: UavFigures(**f) for f in meta["uavs"]}
        return state

    def matches(self, grid: GridSpec, prior: np.ndarray, domain: np.ndarray | None = None) -> bool:
        """Whether this state was built on the same grid and prior (e.g. a checkpoint vs. the live prior)."""
        if grid != self.grid:
            return False
        other = CoverageState(grid, prior, domain)
        return bool(np.array_equal(other.domain, self.domain) and np.allclose(other.m0, self.m0, rtol=1e-9, atol=0.0))
