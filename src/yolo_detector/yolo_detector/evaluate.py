"""Detector recall per GSD group (the paper's Tables 1 and 6) -> the coverage model's recall table.

Input: a labelled image set in YOLO format (``images/*.jpg|png`` and ``labels/*.txt``
with ``class cx cy w h`` normalised), each image's nadir GSD [cm/px] from a CSV (columns
``name, gsd_cm``; ``make_dataset`` writes ``meta_<split>.csv``), and either a model (run
tiled, as in flight) or precomputed detections (YOLO-format ``class cx cy w h score``
files, one per image, e.g. from another detector).

A labelled person counts as detected when a detection of the class overlaps it with
IoU >= ``match_iou`` (each detection matches at most one person; greedy by score).
Recall of a GSD bin = detected / labelled over the images whose GSD falls in the bin
(bins ``[gsd_min, gsd_max)`` of ``bin_width``, the last one closed). The output CSV has
the columns ``gsd_min_cm, gsd_max_cm, recall`` read by ``coverage_tracker.recall``,
plus ``recall_ci95_lo, recall_ci95_hi`` (the Wilson score interval of the binomial
proportion, 95 %), ``precision`` (detected / (detected + false positives) in the bin),
``people, detected, false_positives, images``. ``--min-people`` refuses a table with a
bin of fewer labelled people (too wide an interval to steer a search by). With a model, a
``# measured_with:`` comment records the detector settings (and the model's SHA-256) the
table holds for; a mission flying other settings refuses the table.

Bins without labelled people cannot be measured: they are an error unless
``--empty-bins zero`` (recall 0: the coverage model must take no credit there).
"""
from __future__ import annotations

import argparse
import csv
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from coverage_tracker.recall import file_sha256, measured_with_comment
from yolo_detector.detector import DEFAULT_INFERENCE_GSD_CM, PersonDetector
from yolo_detector.tiling import pairwise_overlap

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff")


class EvaluationError(ValueError):
    pass


@dataclass(frozen=True)
class BinResult:
    gsd_min: float
    gsd_max: float
    people: int
    detected: int
    false_positives: int
    images: int

    @property
    def recall(self) -> float:
        return self.detected / self.people if self.people else float("nan")

    @property
    def precision(self) -> float:
        n = self.detected + self.false_positives
        return self.detected / n if n else float("nan")


def wilson_interval(successes: int, trials: int, z: float = 1.959964) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (95 % for the default ``z``)."""
    if trials <= 0:
        return float("nan"), float("nan")
    p = successes / trials
    denom = 1.0 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denom
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def read_yolo_file(path: Path, width: int, height: int, with_score: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(boxes (n, 4) px, classes (n,), scores (n,)) of a YOLO-format text file; missing = empty."""
    boxes, classes, scores = [], [], []
    if path.is_file():
        for k, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            parts = line.split()
            if not parts or parts[0].startswith("#"):
                continue
            need = 6 if with_score else 5
            if len(parts) < need - (1 if with_score else 0):
                raise EvaluationError(f"{path}:{k}: expected 'class cx cy w h{' score' if with_score else ''}'")
            try:
                vals = [float(v) for v in parts[:need]]
            except ValueError as exc:
                raise EvaluationError(f"{path}:{k}: not a number ({exc})") from exc
            if not all(math.isfinite(v) for v in vals):
                raise EvaluationError(f"{path}:{k}: values must be finite")
            c, cx, cy, w, h = vals[:5]
            boxes.append([(cx - w / 2) * width, (cy - h / 2) * height, (cx + w / 2) * width, (cy + h / 2) * height])
            classes.append(int(c))
            scores.append(vals[5] if with_score and len(vals) > 5 else 1.0)
    return (np.array(boxes, dtype=float).reshape(-1, 4), np.array(classes, dtype=int), np.array(scores, dtype=float))


def match(gt: np.ndarray, det: np.ndarray, scores: np.ndarray, iou_threshold: float = 0.5) -> tuple[int, int]:
    """(labelled people detected, unmatched detections): greedy one-to-one matching by score."""
    if len(gt) == 0:
        return 0, len(det)
    if len(det) == 0:
        return 0, 0
    iou, _ = pairwise_overlap(det, gt)
    used = np.zeros(len(gt), dtype=bool)
    hits = 0
    for i in np.argsort(-scores, kind="stable"):
        cand = np.where(~used & (iou[i] >= iou_threshold), iou[i], -1.0)
        j = int(np.argmax(cand))
        if cand[j] >= 0:
            used[j] = True
            hits += 1
    return hits, len(det) - hits


def gsd_bins(gsd_min: float = 0.5, gsd_max: float = 6.5, width: float = 0.5) -> np.ndarray:
    n = int(round((gsd_max - gsd_min) / width))
    if n < 1 or not math.isclose(gsd_min + n * width, gsd_max, abs_tol=1e-9):
        raise EvaluationError(f"GSD range [{gsd_min}, {gsd_max}] is not a whole number of {width} bins")
    return gsd_min + width * np.arange(n + 1)


def recall_table(records, edges: np.ndarray) -> list[BinResult]:
    """Bin per-image records ``(gsd_cm, people, detected, false_positives)``."""
    out = []
    last = len(edges) - 2
    for k in range(len(edges) - 1):
        lo, hi = edges[k], edges[k + 1]
        sel = [r for r in records if (lo <= r[0] < hi) or (k == last and r[0] == hi)]
        out.append(BinResult(float(lo), float(hi), sum(r[1] for r in sel), sum(r[2] for r in sel),
                             sum(r[3] for r in sel), len(sel)))
    return out


def write_recall_csv(path: Path, bins: list[BinResult], empty: str = "error", header: str = "",
                     min_people: int = 0) -> None:
    rows = []
    for b in bins:
        if 0 < b.people < min_people:
            raise EvaluationError(f"GSD bin [{b.gsd_min}, {b.gsd_max}) has {b.people} labelled people, fewer than "
                                  f"--min-people {min_people}; add images")
        r = b.recall
        if not math.isfinite(r):
            if empty != "zero":
                raise EvaluationError(f"GSD bin [{b.gsd_min}, {b.gsd_max}) has no labelled people; "
                                      "add images or pass --empty-bins zero")
            r = 0.0
        rows.append((b, r))
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="", encoding="utf-8") as f:
        for line in header.splitlines():
            f.write(f"# {line}\n")
        w = csv.writer(f, lineterminator="\n")  # one line ending in the file (the comments have \n)
        w.writerow(["gsd_min_cm", "gsd_max_cm", "recall", "recall_ci95_lo", "recall_ci95_hi", "precision", "people",
                    "detected", "false_positives", "images"])
        for b, r in rows:
            lo, hi = wilson_interval(b.detected, b.people) if b.people else (0.0, 0.0)
            prec = b.precision
            w.writerow([f"{b.gsd_min:g}", f"{b.gsd_max:g}", f"{r:.4f}", f"{lo:.4f}", f"{hi:.4f}",
                        f"{prec:.4f}" if math.isfinite(prec) else "nan", b.people, b.detected, b.false_positives,
                        b.images])


def read_gsd_csv(path: Path) -> dict[str, float]:
    with open(path, encoding="utf-8") as f:
        rows = list(csv.DictReader(line for line in f if not line.startswith("#")))
    if not rows or "gsd_cm" not in rows[0] or "name" not in rows[0]:
        raise EvaluationError(f"{path}: needs columns 'name' and 'gsd_cm'")
    return {Path(r["name"]).stem: float(r["gsd_cm"]) for r in rows}


def evaluate(images_dir: Path, labels_dir: Path, gsd: dict[str, float], *, detector=None,
             predictions_dir: Path | None = None, match_iou: float = 0.5, class_id: int = 0,
             progress: bool = False) -> list[tuple[float, int, int, int]]:
    """Per-image ``(gsd_cm, people, detected, false_positives)`` for every image that has a GSD."""
    import cv2

    if (detector is None) == (predictions_dir is None):
        raise EvaluationError("give exactly one of a detector or a predictions folder")
    images = sorted(p for p in Path(images_dir).iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not images:
        raise EvaluationError(f"no images in {images_dir}")
    records = []
    for k, img_path in enumerate(images):
        if img_path.stem not in gsd:
            raise EvaluationError(f"no GSD for image {img_path.name} in the GSD table")
        bgr = cv2.imread(str(img_path), cv2.IMREAD_COLOR)
        if bgr is None:
            raise EvaluationError(f"cannot read image {img_path}")
        h, w = bgr.shape[:2]
        gt, gcls, _ = read_yolo_file(Path(labels_dir) / f"{img_path.stem}.txt", w, h)
        gt = gt[gcls == class_id]
        if detector is not None:
            det = detector.detect(bgr[..., ::-1], gsd[img_path.stem])
            db, ds = det.boxes[det.classes == class_id], det.scores[det.classes == class_id]
        else:
            db, dc, ds = read_yolo_file(Path(predictions_dir) / f"{img_path.stem}.txt", w, h, with_score=True)
            db, ds = db[dc == class_id], ds[dc == class_id]
        hits, fp = match(gt, db, ds, match_iou)
        records.append((gsd[img_path.stem], len(gt), hits, fp))
        if progress:
            print(f"\r{k + 1}/{len(images)}", end="", file=sys.stderr, flush=True)
    if progress:
        print(file=sys.stderr)
    return records


# CPU features that choose ONNX Runtime's and torch's integer kernels: an int8 model's
# detections can differ between CPUs with and without VNNI (models/README.md)
INT8_CPU_FLAGS = ("avx2", "avx512f", "avx512_vnni", "avx_vnni", "amx_int8")


def cpu_description(cpuinfo: Path = Path("/proc/cpuinfo")) -> str:
    """``"<model name>; <the INT8_CPU_FLAGS it has>"``, or "unknown CPU" where /proc/cpuinfo
    (Linux) is not readable."""
    try:
        text = cpuinfo.read_text(errors="replace")
    except OSError:
        return "unknown CPU"
    first_processor = text.split("\n\n", 1)[0]
    fields = {key.strip(): value.strip() for key, _, value in
              (line.partition(":") for line in first_processor.splitlines() if ":" in line)}
    flags = set(fields.get("flags", "").split())
    present = [flag for flag in INT8_CPU_FLAGS if flag in flags]
    return f"{fields.get('model name', 'unknown CPU')}; {' '.join(present) or 'no avx2 or vnni'}"


def _runtime_version(backend: str) -> str:
    package = "onnxruntime" if backend == "onnxruntime" else "torch"
    try:
        from importlib.metadata import version

        return f"{package} {version(package)}"
    except Exception:  # noqa: BLE001 - a version we cannot read is only left out
        return package


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="Recall per GSD bin of a detector on a labelled image set.")
    ap.add_argument("--images", required=True, help="folder of images")
    ap.add_argument("--labels", required=True, help="folder of YOLO-format label files")
    ap.add_argument("--gsd-csv", required=True, help="CSV with columns name, gsd_cm (e.g. meta_test.csv)")
    ap.add_argument("--model", help="model file (.pt / .onnx); default: the shipped model")
    ap.add_argument("--predictions", help="folder of YOLO-format detections with scores (instead of a model)")
    ap.add_argument("--backend", default="ultralytics")
    ap.add_argument("--confidence", type=float, default=0.5)
    ap.add_argument("--iou", type=float, default=0.5, help="NMS IoU")
    ap.add_argument("--match-iou", type=float, default=0.5)
    ap.add_argument("--inference-gsd", type=float, default=DEFAULT_INFERENCE_GSD_CM,
                    help="images finer than this GSD [cm/px] are downscaled to it before detection, as the "
                         "node does (default: the node's, %(default)s; 0: never)")
    ap.add_argument("--gsd-min", type=float, default=0.5)
    ap.add_argument("--gsd-max", type=float, default=6.5)
    ap.add_argument("--bin-width", type=float, default=0.5)
    ap.add_argument("--empty-bins", choices=("error", "zero"), default="error")
    ap.add_argument("--min-people", type=int, default=0, help="refuse bins with fewer labelled people (e.g. 50)")
    ap.add_argument("--out", required=True, help="recall table CSV to write")
    a = ap.parse_args(argv)
    try:
        gsd = read_gsd_csv(Path(a.gsd_csv))
        detector = None
        if not a.predictions:
            detector = PersonDetector(a.model, backend=a.backend, confidence=a.confidence, iou=a.iou,
                                      inference_gsd_cm=a.inference_gsd)
        records = evaluate(Path(a.images), Path(a.labels), gsd, detector=detector,
                           predictions_dir=Path(a.predictions) if a.predictions else None,
                           match_iou=a.match_iou, progress=True)
        bins = recall_table(records, gsd_bins(a.gsd_min, a.gsd_max, a.bin_width))
        source = a.predictions or str(detector.model_path)
        scaled = (f", images finer than {detector.inference_gsd_cm:g} cm/px downscaled to it"
                  if detector is not None and detector.inference_gsd_cm > 0 else "")
        header = (f"Recall per GSD bin of {Path(source).name} on {a.images}\n"
                  f"confidence {a.confidence}, match IoU {a.match_iou}, backend {a.backend}{scaled}; "
                  f"recall_ci95: Wilson score interval; written by evaluate_detector")
        if detector is not None:
            header += f"\nmeasured on: {cpu_description()}; {_runtime_version(a.backend)}"
            header += "\n" + measured_with_comment({
                **detector.recall_settings(), "backend": a.backend, "match_iou": a.match_iou,
                "model": detector.model_path.name, "model_sha256": file_sha256(detector.model_path)})
        write_recall_csv(Path(a.out), bins, a.empty_bins, min_people=a.min_people, header=header)
    except (EvaluationError, OSError, RuntimeError) as exc:
        print(f"evaluate_detector: {exc}", file=sys.stderr)
        return 2
    total_p = sum(b.people for b in bins)
    total_d = sum(b.detected for b in bins)
    print(f"{a.out}: overall recall {total_d}/{total_p} = {total_d / max(total_p, 1):.3f}")
    for b in bins:
        lo, hi = wilson_interval(b.detected, b.people)
        print(f"  [{b.gsd_min:.1f}, {b.gsd_max:.1f}) cm/px: {b.detected}/{b.people}  recall {b.recall:.3f} "
              f"[{lo:.3f}, {hi:.3f}]  FP {b.false_positives}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
