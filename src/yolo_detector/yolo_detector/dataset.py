"""Synthetic aerial person dataset (YOLO format) rendered with ``sim_uav.camera_render``.

Each sample is one 512 x 512 nadir image, i.e. one detector tile, rendered by a virtual
camera that has the angular pixel size of one of the paper's cameras (Table 3) and flies
at the height that gives a GSD drawn uniformly from ``[gsd_min, gsd_max]`` (the paper's
0.5 to 6.5 cm/px). Terrain is a local sloped, bumpy DEM; ground texture, sun, people
(count, poses, clothing) and a small gimbal tilt are random. Everything derives from
``(seed, split, index)``, so a dataset is reproducible sample by sample whatever the
number of worker processes.

Layout (ultralytics): ``images/<split>/*.jpg``, ``labels/<split>/*.txt`` (``0 cx cy w h``
normalised), ``meta_<split>.csv`` (name, GSD, camera, people labelled) and ``data.yaml``.
"""
from __future__ import annotations

import argparse
import csv
import math
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

TILE = 512
CAMERAS = ("zenmuse_x5s", "mavic_2_enterprise_dual", "zenmuse_z30")
SPLIT_IDS = {"train": 1, "val": 2, "test": 3}


def _ensure_paths() -> None:
    """Running from source: make sim_uav importable next to this package."""
    here = Path(__file__).resolve().parents[2]
    for pkg in ("sim_uav", "coverage_tracker", "sar_common"):
        p = here / pkg
        if p.is_dir() and str(p) not in sys.path:
            sys.path.append(str(p))


def tile_camera(preset: str, size: int = TILE):
    """A ``size x size`` camera with the angular pixel size of a preset (a tile of its image)."""
    from sar_common.presets import camera_spec

    spec = camera_spec(preset)
    fx = (spec.image_width / 2.0) / math.tan(spec.horizontal_fov / 2.0)
    fy = (spec.image_height / 2.0) / math.tan(spec.vertical_fov / 2.0)
    return replace(spec, name=f"{preset}_tile", horizontal_fov=2 * math.atan(size / 2.0 / fx),
                   vertical_fov=2 * math.atan(size / 2.0 / fy), image_width=size, image_height=size)


def height_for_gsd(spec, gsd_cm: float) -> float:
    """Nadir height [m] at which the coarser axis of eqs. (7)-(8) gives ``gsd_cm``."""
    return gsd_cm / max(spec.gsd_cm(1.0))


def _draw_gsd(rng: np.random.Generator, index: int, gsd_range, strata: int) -> float:
    """The sample's GSD: uniform over the range, or with ``strata`` > 0 uniform inside stratum
    ``index % strata`` of equal width (every bin of a test set gets the same number of images)."""
    lo, hi = gsd_range
    if strata > 0:
        width = (hi - lo) / strata
        lo = lo + (index % strata) * width
        hi = lo + width
    return float(rng.uniform(lo, hi))


def render_sample(seed: int, split: str, index: int, gsd_range=(0.5, 6.5), size: int = TILE, strata: int = 0):
    """Render one sample: returns ``(image, boxes (n, 4) px, gsd_cm, camera preset)``."""
    _ensure_paths()
    from scipy.spatial.transform import Rotation

    from sar_common.grid import GridSpec
    from sim_uav.camera_render import Sun, nadir_rotation, random_person, render_image

    rng = np.random.default_rng([int(seed), SPLIT_IDS.get(split, 9), int(index)])
    preset = CAMERAS[int(rng.integers(len(CAMERAS)))]
    spec = tile_camera(preset, size)
    gsd = _draw_gsd(rng, index, gsd_range, strata)
    h = height_for_gsd(spec, gsd)
    side = size * gsd / 100.0  # footprint side [m]
    half = side / 2.0 + 8.0
    res = float(np.clip(side / 16.0, 0.25, 2.0))
    n_cells = int(math.ceil(2 * half / res)) + 1
    grid = GridSpec(-half, -half, res, n_cells, n_cells)
    X, Y = grid.meshgrid()
    sx, sy = rng.uniform(-0.25, 0.25, 2)
    bumps = sum(rng.uniform(0.1, 0.6) * np.sin(X / rng.uniform(3, 12) + rng.uniform(0, 6))
                * np.cos(Y / rng.uniform(3, 12) + rng.uniform(0, 6)) for _ in range(2))
    z = sx * X + sy * Y + bumps
    z0 = float(grid.sample_bilinear(z, 0.0, 0.0))
    yaw = float(rng.uniform(-math.pi, math.pi))
    tilt = Rotation.from_euler("xy", rng.uniform(-0.05, 0.05, 2)).as_matrix()
    rotation = nadir_rotation(yaw) @ tilt
    if rng.uniform() < 0.05:
        n_people = 0
    else:
        n_people = int(np.clip(rng.integers(2, 6) + int(side * side / 45.0), 1, 22))
    people = [random_person(rng, *rng.uniform(-0.55 * side, 0.55 * side, 2)) for _ in range(n_people)]
    sun = Sun(azimuth=float(rng.uniform(-math.pi, math.pi)), elevation=float(rng.uniform(math.radians(30), math.radians(70))))
    result = render_image(grid, z, (0.0, 0.0, z0 + h), spec, orientation=rotation, people=people,
                          seed=int(rng.integers(2**31)), sun=sun, sensor_noise=float(rng.uniform(1, 5)),
                          blur_sigma=float(rng.uniform(0.4, 0.9)), rng=rng)
    boxes = np.array(result.labels(), dtype=float).reshape(-1, 4)
    return result.image, boxes, gsd, preset


def write_yolo_labels(path: Path, boxes: np.ndarray, width: int, height: int) -> None:
    with open(path, "w", encoding="utf-8") as f:
        for x0, y0, x1, y1 in boxes:
            f.write(f"0 {(x0 + x1) / 2 / width:.6f} {(y0 + y1) / 2 / height:.6f} "
                    f"{(x1 - x0) / width:.6f} {(y1 - y0) / height:.6f}\n")


def sample_draws(seed: int, split: str, index: int, gsd_range=(0.5, 6.5), strata: int = 0) -> tuple[str, float]:
    """(camera preset, GSD) of a sample without rendering it (the first draws of its generator)."""
    rng = np.random.default_rng([int(seed), SPLIT_IDS.get(split, 9), int(index)])
    preset = CAMERAS[int(rng.integers(len(CAMERAS)))]
    return preset, _draw_gsd(rng, index, gsd_range, strata)


def _job(args) -> tuple[str, float, str, int]:
    out, seed, split, index, gsd_range, strata = args
    import cv2

    name = f"{split}_{index:05d}"
    img_p = Path(out) / "images" / split / f"{name}.jpg"
    lab_p = Path(out) / "labels" / split / f"{name}.txt"
    if img_p.is_file() and lab_p.is_file():  # resume: samples are deterministic
        preset, gsd = sample_draws(seed, split, index, gsd_range, strata)
        return name, gsd, preset, len(lab_p.read_text(encoding="utf-8").splitlines())
    image, boxes, gsd, preset = render_sample(seed, split, index, gsd_range, strata=strata)
    write_yolo_labels(lab_p.with_suffix(".tmp"), boxes, image.shape[1], image.shape[0])
    cv2.imwrite(str(img_p), image[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, 92])
    lab_p.with_suffix(".tmp").replace(lab_p)
    return name, gsd, preset, len(boxes)


def make_dataset(out: str | Path, counts: dict[str, int], seed: int = 0, gsd_range=(0.5, 6.5),
                 workers: int = 1, progress: bool = True, strata: int = 0) -> Path:
    """Render a dataset into ``out``; returns the path of its ``data.yaml``. ``strata`` > 0
    spreads the GSDs evenly over that many equal bins (see :func:`_draw_gsd`)."""
    out = Path(out)
    if not (0 < gsd_range[0] < gsd_range[1]):
        raise ValueError(f"invalid GSD range {gsd_range}")
    jobs = []
    for split, n in counts.items():
        if split not in SPLIT_IDS:
            raise ValueError(f"unknown split {split!r}; use {sorted(SPLIT_IDS)}")
        (out / "images" / split).mkdir(parents=True, exist_ok=True)
        (out / "labels" / split).mkdir(parents=True, exist_ok=True)
        jobs += [(str(out), seed, split, i, tuple(gsd_range), int(strata)) for i in range(int(n))]
    if workers > 1:
        from multiprocessing import get_context

        with get_context("spawn").Pool(workers) as pool:
            rows = []
            for k, row in enumerate(pool.imap(_job, jobs, chunksize=2)):
                rows.append(row)
                if progress:
                    print(f"\r{k + 1}/{len(jobs)}", end="", file=sys.stderr, flush=True)
    else:
        rows = []
        for k, job in enumerate(jobs):
            rows.append(_job(job))
            if progress:
                print(f"\r{k + 1}/{len(jobs)}", end="", file=sys.stderr, flush=True)
    if progress:
        print(file=sys.stderr)
    for split in counts:
        with open(out / f"meta_{split}.csv", "w", newline="", encoding="utf-8") as f:
            w = csv.writer(f)
            w.writerow(["name", "gsd_cm", "camera", "people"])
            for name, gsd, preset, n in rows:
                if name.startswith(split + "_"):
                    w.writerow([name, f"{gsd:.4f}", preset, n])
    data = out / "data.yaml"
    lines = [f"path: {out.resolve()}"] + [f"{s}: images/{s}" for s in counts] + ["names:", "  0: person"]
    if "val" not in counts and "train" in counts:
        lines.insert(2, "val: images/train")
    data.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return data


def read_gsd_meta(root: str | Path, split: str) -> dict[str, float]:
    """name -> GSD [cm/px] from a dataset's ``meta_<split>.csv``."""
    with open(Path(root) / f"meta_{split}.csv", encoding="utf-8") as f:
        return {r["name"]: float(r["gsd_cm"]) for r in csv.DictReader(f)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, help="output folder (e.g. .cache/datasets/persons)")
    ap.add_argument("--train", type=int, default=300)
    ap.add_argument("--val", type=int, default=60)
    ap.add_argument("--test", type=int, default=0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--gsd-min", type=float, default=0.5)
    ap.add_argument("--gsd-max", type=float, default=6.5)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--strata", type=int, default=0,
                    help="spread the GSDs evenly over this many equal bins (test sets: the same images per bin)")
    a = ap.parse_args(argv)
    counts = {k: v for k, v in (("train", a.train), ("val", a.val), ("test", a.test)) if v > 0}
    try:
        path = make_dataset(a.out, counts, a.seed, (a.gsd_min, a.gsd_max), max(1, a.workers), strata=max(0, a.strata))
    except (ValueError, OSError) as exc:
        print(f"make_dataset: {exc}", file=sys.stderr)
        return 2
    print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
