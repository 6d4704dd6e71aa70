"""Detector recall as a function of ground sampling distance (the paper's Table 1).

A recall table is a CSV file with the columns ``gsd_min_cm``, ``gsd_max_cm`` and
``recall`` (further columns are ignored; lines starting with ``#`` and blank lines are
comments). One comment may record, as a JSON object, the detector settings the table was
measured at: ``# measured_with: {"confidence": 0.5, ...}`` (``evaluate_detector`` writes it;
:data:`RECALL_DETECTOR_SETTINGS` are the ones a mission must fly the same). Bins are half-open ``[gsd_min, gsd_max)`` except the last, which includes
its upper edge; they must be sorted, contiguous and non-overlapping.

``recall_at`` extends the table as follows:

- below the first bin: the first bin's recall (finer images are at least as good as
  the finest characterised ones);
- above the last bin: 0, because the detector was not characterised there and the
  search model must not take credit for images it cannot vouch for;
- NaN GSD: 0 (no credit for undefined geometry).
"""
from __future__ import annotations

import csv
import hashlib
import io
import json
from dataclasses import dataclass, field
from typing import Any
from pathlib import Path

import numpy as np

REQUIRED_COLUMNS = ("gsd_min_cm", "gsd_max_cm", "recall")
_PACKAGE = "coverage_tracker"
# The paper's Table 1: the default, because an image-free simulation models the paper's
# detector (the rule: the table of the detector that produces the detections).
PAPER_TABLE_NAME = "recall_paper_table1.csv"
# Measured by evaluate_detector on the project's own model (yolo_detector/models) over
# rendered scenes it was not trained on: the table of a mission with that detector in the loop.
MEASURED_TABLE_NAME = "recall_measured_yolov8n.csv"
# A detector model's own table lies beside it: <model without suffix> + this.
MODEL_TABLE_SUFFIX = ".recall.csv"
# The yolo_detector settings (its parameter names) that change recall: a table measured at
# one value says nothing about another, so a mission flying other values is refused.
RECALL_DETECTOR_SETTINGS = ("confidence", "iou", "tile_size", "min_overlap", "inference_gsd_cm")
MEASURED_WITH_TAG = "measured_with:"  # after the '#' of the comment that records them
_EDGE_TOL = 1e-9  # [cm] tolerance when checking that bins are contiguous


class RecallTableError(ValueError):
    """A recall table file that cannot be used; the message names the file and line."""


def _config_dirs() -> list[Path]:
    """Where the package's config files can be: installed share dir, then the source tree."""
    dirs = []
    try:
        from ament_index_python.packages import get_package_share_directory

        dirs.append(Path(get_package_share_directory(_PACKAGE)) / "config")
    except Exception:  # noqa: BLE001 - ament index missing or package not installed
        pass
    dirs.append(Path(__file__).resolve().parent.parent / "config")
    return dirs


def _config_file(name: str) -> Path:
    for directory in _config_dirs():
        candidate = directory / name
        if candidate.is_file():
            return candidate
    raise FileNotFoundError(
        f"recall table {name} not found in any of: " + ", ".join(str(d) for d in _config_dirs())
    )


def default_table_path() -> Path:
    """Path of the default recall table: the paper's Table 1 (image-free simulation)."""
    return _config_file(PAPER_TABLE_NAME)


def paper_table_path() -> Path:
    """Path of the paper's Table 1."""
    return _config_file(PAPER_TABLE_NAME)


def measured_table_path() -> Path:
    """Path of the table measured on the project's shipped detector (``person_yolov8n``)."""
    return _config_file(MEASURED_TABLE_NAME)


def model_table_path(model_path: str | Path) -> Path:
    """Where the recall table of a detector model lies: ``<model without suffix>.recall.csv``."""
    p = Path(model_path)
    return p.with_name(p.stem + MODEL_TABLE_SUFFIX)


def file_sha256(path: str | Path) -> str:
    """Hex SHA-256 of a file (names the exact table a run used)."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


@dataclass(frozen=True)
class RecallTable:
    """Piecewise-constant recall over GSD bins [cm/px]."""

    gsd_min_cm: np.ndarray  # (n,) lower bin edges
    gsd_max_cm: np.ndarray  # (n,) upper bin edges
    recall: np.ndarray      # (n,) recall in [0, 1]
    source: str = ""
    # detector settings the table was measured at (the ``measured_with`` comment); {} if unknown
    measured_with: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        lo = np.asarray(self.gsd_min_cm, dtype=float)
        hi = np.asarray(self.gsd_max_cm, dtype=float)
        rc = np.asarray(self.recall, dtype=float)
        where = f" in {self.source}" if self.source else ""
        if lo.ndim != 1 or lo.shape != hi.shape or lo.shape != rc.shape:
            raise RecallTableError(f"recall table{where}: bin arrays must be 1-D of equal length")
        if lo.size == 0:
            raise RecallTableError(f"recall table{where} has no bins")
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(np.isfinite(rc))):
            raise RecallTableError(f"recall table{where}: all values must be finite numbers")
        if np.any(lo < 0):
            raise RecallTableError(f"recall table{where}: GSD bin edges must be >= 0")
        bad = np.flatnonzero(hi <= lo)
        if bad.size:
            i = int(bad[0])
            raise RecallTableError(f"recall table{where}: bin {i + 1} is empty or reversed ({lo[i]} .. {hi[i]} cm)")
        gaps = np.flatnonzero(np.abs(lo[1:] - hi[:-1]) > _EDGE_TOL)
        if gaps.size:
            i = int(gaps[0])
            kind = "overlaps" if lo[i + 1] < hi[i] else "leaves a gap after"
            raise RecallTableError(
                f"recall table{where}: bin {i + 2} ({lo[i + 1]} .. {hi[i + 1]} cm) {kind} bin {i + 1} "
                f"({lo[i]} .. {hi[i]} cm); bins must be sorted, contiguous and non-overlapping"
            )
        bad = np.flatnonzero((rc < 0) | (rc > 1))
        if bad.size:
            i = int(bad[0])
            raise RecallTableError(f"recall table{where}: recall {rc[i]} of bin {i + 1} is outside [0, 1]")
        for name, arr in (("gsd_min_cm", lo), ("gsd_max_cm", hi), ("recall", rc)):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @property
    def min_gsd_cm(self) -> float:
        return float(self.gsd_min_cm[0])

    @property
    def max_gsd_cm(self) -> float:
        """Coarsest GSD the detector is characterised for; recall is 0 beyond it."""
        return float(self.gsd_max_cm[-1])

    def recall_at(self, gsd_cm: np.ndarray | float) -> np.ndarray:
        """Recall for GSD values [cm/px] (any shape); see the module docstring for the edges."""
        g = np.asarray(gsd_cm, dtype=float)
        # Interior edges only: searchsorted with side='right' puts g == edge into the upper bin.
        idx = np.searchsorted(self.gsd_max_cm[:-1], g, side="right")
        out = self.recall[np.clip(idx, 0, self.recall.size - 1)]
        out = np.where((g > self.max_gsd_cm) | np.isnan(g), 0.0, out)
        return out

    @classmethod
    def from_csv_text(cls, text: str, source: str = "<text>") -> "RecallTable":
        measured_with = _measured_with(text, source)
        lines = [
            (number, line)
            for number, line in enumerate(text.splitlines(), start=1)
            if line.strip() and not line.lstrip().startswith("#")
        ]
        if not lines:
            raise RecallTableError(f"{source}: no header line (expected columns {', '.join(REQUIRED_COLUMNS)})")
        header_number, header_line = lines[0]
        header = [h.strip() for h in next(csv.reader(io.StringIO(header_line)))]
        missing = [c for c in REQUIRED_COLUMNS if c not in header]
        if missing:
            raise RecallTableError(
                f"{source}:{header_number}: header {header} lacks column(s) {missing}; "
                f"expected {', '.join(REQUIRED_COLUMNS)}"
            )
        cols = [header.index(c) for c in REQUIRED_COLUMNS]
        rows = []
        for number, line in lines[1:]:
            fields = [f.strip() for f in next(csv.reader(io.StringIO(line)))]
            if len(fields) < len(header):
                raise RecallTableError(f"{source}:{number}: expected {len(header)} fields, got {len(fields)}: {line!r}")
            try:
                rows.append([float(fields[i]) for i in cols])
            except ValueError as exc:
                raise RecallTableError(f"{source}:{number}: not a number in {line!r} ({exc})") from None
        if not rows:
            raise RecallTableError(f"{source}: header but no bins")
        data = np.array(rows, dtype=float)
        try:
            return cls(data[:, 0], data[:, 1], data[:, 2], source=source, measured_with=measured_with)
        except RecallTableError:
            raise
        except ValueError as exc:  # pragma: no cover - defensive
            raise RecallTableError(f"{source}: {exc}") from None

    def setting_mismatches(self, settings: dict[str, Any]) -> list[str]:
        """``"name value (table: measured)"`` for each of :data:`RECALL_DETECTOR_SETTINGS`
        that ``settings`` (a detector's parameters) and the table both give, with other values."""
        out = []
        for name in RECALL_DETECTOR_SETTINGS:
            if name not in settings or name not in self.measured_with:
                continue
            flown, measured = settings[name], self.measured_with[name]
            try:
                same = bool(np.isclose(float(flown), float(measured), rtol=1e-9, atol=1e-12))
            except (TypeError, ValueError):
                same = flown == measured
            if not same:
                out.append(f"{name} {flown} (table: {measured})")
        return out

    @classmethod
    def load(cls, path: str | Path | None = None) -> "RecallTable":
        """Load a table; ``None`` or ``''`` loads the default (the paper's Table 1)."""
        p = default_table_path() if path is None or str(path) == "" else Path(path)
        try:
            text = p.read_text(encoding="utf-8")
        except OSError as exc:
            raise RecallTableError(f"cannot read recall table {p}: {exc}") from None
        return cls.from_csv_text(text, source=str(p))


def measured_with_comment(settings: dict[str, Any]) -> str:
    """The comment text (without ``#``) that records the settings a table was measured at."""
    return f"{MEASURED_WITH_TAG} {json.dumps(settings, sort_keys=True)}"


def _measured_with(text: str, source: str) -> dict[str, Any]:
    found: dict[str, Any] | None = None
    for number, line in enumerate(text.splitlines(), start=1):
        body = line.strip()
        if not body.startswith("#"):
            continue
        body = body[1:].strip()
        if not body.startswith(MEASURED_WITH_TAG):
            continue
        if found is not None:
            raise RecallTableError(f"{source}:{number}: a second '{MEASURED_WITH_TAG}' comment")
        try:
            found = json.loads(body[len(MEASURED_WITH_TAG):])
        except json.JSONDecodeError as exc:
            raise RecallTableError(f"{source}:{number}: '{MEASURED_WITH_TAG}' is not JSON ({exc})") from None
        if not isinstance(found, dict):
            raise RecallTableError(f"{source}:{number}: '{MEASURED_WITH_TAG}' must be a JSON object")
    return found or {}
