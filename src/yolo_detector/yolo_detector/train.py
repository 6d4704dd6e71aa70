"""Train the shipped person detector: YOLOv8n from its YAML (no pretrained weights).

Settings that made a from-scratch YOLOv8n converge on a few hundred synthetic 512 px
tiles on a CPU (see docs/notes): ``nbs=16`` (the default 64 leaves a handful of optimiser
steps per epoch), one warm-up epoch, ``close_mosaic=2``, many people per tile. The
best weights are saved with the optimiser stripped (about 6 MB) and exported to ONNX.

Usage::

    make_dataset --out .cache/datasets/persons --train 320 --val 64 --seed 0
    train_detector --data .cache/datasets/persons/data.yaml --epochs 18 \
        --out src/yolo_detector/models/person_yolov8n.pt --onnx

``--smoke`` runs one tiny epoch (CI): it checks that the pipeline works, not the model.
"""
from __future__ import annotations

import argparse
import shutil
import sys
import time
from pathlib import Path

from yolo_detector import offline_env


def set_class_names(weights: Path, names: dict[int, str]) -> None:
    """Write the class names into a checkpoint (ultralytics renames single-class runs 'item')."""
    import torch

    ckpt = torch.load(str(weights), map_location="cpu", weights_only=False)
    for key in ("model", "ema"):
        if ckpt.get(key) is not None:
            ckpt[key].names = dict(names)
    torch.save(ckpt, str(weights))


def train(data: str, out: str, epochs: int = 18, imgsz: int = 512, batch: int = 16, seed: int = 0,
          workers: int = 0, project: str | None = None, name: str = "train", fraction: float = 1.0,
          export_onnx: bool = True, threads: int | None = None, patience: int = 100, nbs: int = 16,
          warmup_epochs: float = 1.0, close_mosaic: int = 2, init: str | None = None,
          lr0: float | None = None, lrf: float = 0.01) -> dict:
    """Train, then copy ``best.pt`` (optimiser stripped) to ``out`` and export ``.onnx`` beside it.

    ``init``: weights of an earlier run of this script to continue from (a second stage);
    default: the bare ``yolov8n.yaml`` architecture. ``lr0``: AdamW learning rate (default:
    ultralytics' automatic choice, AdamW 0.002 for short runs); continue with a low one
    (e.g. 3e-4): a fresh AdamW at 0.002 undoes much of what the first stage learnt.
    """
    offline_env.use_threads(threads)
    from ultralytics import YOLO

    offline_env.use_threads(threads)
    project = project or str(offline_env.CACHE / "runs")
    # From the bare architecture (nothing is downloaded), or continuing from our own weights.
    model = YOLO(str(init)) if init else YOLO("yolov8n.yaml")
    t0 = time.time()
    model.train(
        data=data, epochs=epochs, imgsz=imgsz, batch=batch, nbs=nbs, warmup_epochs=warmup_epochs,
        close_mosaic=close_mosaic,
        seed=seed, deterministic=True, workers=workers, device="cpu", project=project, name=name,
        exist_ok=True, pretrained=bool(init), amp=False, plots=False, fraction=fraction, patience=patience,
        verbose=False, lrf=lrf, **({"optimizer": "AdamW", "lr0": lr0} if lr0 else {}),
    )
    wall = time.time() - t0
    return {**finalize(Path(model.trainer.save_dir), out, imgsz, export_onnx), "wall_s": wall}


def finalize(run_dir: Path, out: str, imgsz: int = 512, export_onnx: bool = True) -> dict:
    """The weights to ship from a training run's folder (its ``best.pt``, else ``last.pt``):
    copied to ``out`` with the optimiser stripped and the class named ``person``, and the
    ``.onnx`` export beside it. Also for a run stopped before its last epoch."""
    from ultralytics import YOLO
    from ultralytics.utils.torch_utils import strip_optimizer

    best = run_dir / "weights" / "best.pt"
    if not best.exists():
        best = run_dir / "weights" / "last.pt"
    if not best.exists():
        raise FileNotFoundError(f"{run_dir / 'weights'} holds neither best.pt nor last.pt")
    out_p = Path(out)
    out_p.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(best, out_p)
    strip_optimizer(str(out_p))
    set_class_names(out_p, {0: "person"})
    result = {"weights": str(out_p), "run_dir": str(run_dir)}
    if export_onnx:
        exported = YOLO(str(out_p)).export(format="onnx", imgsz=imgsz, dynamic=True, simplify=False, opset=17)
        onnx_out = out_p.with_suffix(".onnx")
        if Path(exported).resolve() != onnx_out.resolve():
            shutil.move(exported, onnx_out)
        result["onnx"] = str(onnx_out)
    return result


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="Train the YOLOv8n person detector on a rendered dataset.")
    ap.add_argument("--data", help="data.yaml of a dataset made by make_dataset")
    ap.add_argument("--out", default=str(offline_env.CACHE / "models" / "person_yolov8n.pt"))
    ap.add_argument("--epochs", type=int, default=18)
    ap.add_argument("--imgsz", type=int, default=512)
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--nbs", type=int, default=16, help="nominal batch size (optimiser step every nbs/batch batches)")
    ap.add_argument("--init", help="continue from these weights (an earlier run of this script)")
    ap.add_argument("--lr0", type=float, default=None, help="AdamW learning rate (default: automatic)")
    ap.add_argument("--lrf", type=float, default=0.01, help="final learning rate as a fraction of lr0")
    ap.add_argument("--warmup-epochs", type=float, default=1.0,
                    help="0 when continuing: the warm-up's bias lr of 0.1 would wreck trained weights")
    ap.add_argument("--close-mosaic", type=int, default=2,
                    help="epochs at the end without mosaic (the tiles as the detector meets them)")
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--onnx", action="store_true", help="also export <out>.onnx")
    ap.add_argument("--smoke", action="store_true", help="tiny dataset, 1 epoch, small images (CI)")
    ap.add_argument("--workdir", help="folder for the smoke dataset and training runs (default .cache)")
    ap.add_argument("--finalize", metavar="RUN_DIR",
                    help="train nothing: ship the weights of this run folder (e.g. one stopped early) as --out")
    a = ap.parse_args(argv)
    if a.finalize:
        try:
            res = finalize(Path(a.finalize), a.out, a.imgsz, a.onnx)
        except FileNotFoundError as exc:
            print(f"train_detector: {exc}", file=sys.stderr)
            return 2
        for k, v in res.items():
            print(f"{k}: {v}")
        return 0
    work = Path(a.workdir) if a.workdir else None
    project = str(work / "runs") if work else None
    if a.smoke:
        from yolo_detector.dataset import make_dataset

        root = (work or offline_env.CACHE) / "smoke_dataset"
        data = make_dataset(root, {"train": 4, "val": 2}, seed=123, progress=False)
        res = train(str(data), a.out, epochs=1, imgsz=128, batch=2, seed=a.seed, name="smoke",
                    export_onnx=a.onnx, threads=a.threads, project=project)
    else:
        if not a.data or not Path(a.data).is_file():
            print(f"train_detector: --data must name an existing data.yaml (got {a.data!r})", file=sys.stderr)
            return 2
        res = train(a.data, a.out, a.epochs, a.imgsz, a.batch, a.seed, export_onnx=a.onnx, threads=a.threads,
                    project=project, nbs=a.nbs, init=a.init, warmup_epochs=a.warmup_epochs,
                    close_mosaic=a.close_mosaic, lr0=a.lr0, lrf=a.lrf, name="train2" if a.init else "train")
    for k, v in res.items():
        print(f"{k}: {v}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
