"""Throughput of the tiled detector per camera preset vs SAHI and vs the bare forward pass.

For each camera preset of Table 3 (optionally downscaled) one rendered scene is run
through
- ``ours/ultralytics``: yolo_detector.PersonDetector (tiling, batched predict, merge);
- ``ours/onnxruntime``: the same with the exported ONNX model through ONNX Runtime;
- ``ours/int8``: the same with the int8 model (``quantize_detector``, ``--int8``) through
  ONNX Runtime: the forward pass is the whole cost, so this is where the speed comes from
  (its recall per GSD bin against the float model: ``evaluate_detector`` on the same set);
- ``sahi``: sahi.get_sliced_prediction with the same model, 512 px slices, the same
  >= 100 px overlap, batch size as ours, NMS/IOS post-processing;
- ``bare``: ultralytics predict on the pre-cut tiles only (no tiling, no merging), the
  lower bound of any tiling scheme with this model.
It prints tiles/s and images/s (best of ``--repeat``) and the ratios to SAHI and to bare.

    python bench/bench_detector.py --downscale 2 --repeat 2
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
for pkg in ("yolo_detector", "sim_uav"):
    sys.path.insert(0, str(ROOT / "src" / pkg))

from yolo_detector import offline_env  # noqa: E402,F401


def scene(preset: str, downscale: float):
    from sar_common.grid import GridSpec
    from sar_common.presets import camera_spec
    from sim_uav.camera_render import random_person, render_image

    spec = camera_spec(preset)
    h = 40.0
    grid = GridSpec(-80, -80, 1.0, 160, 160)
    rng = np.random.default_rng(0)
    people = [random_person(rng, x, y) for x, y in rng.uniform(-25, 25, (40, 2))]
    return render_image(grid, np.zeros(grid.shape), (0, 0, h), spec, people=people, downscale=downscale, seed=1).image


def interleaved_best(runs: dict, repeat: int) -> tuple[dict[str, float], dict[str, float]]:
    """Best wall and CPU time of each method over ``repeat`` rounds, the methods taking turns
    in every round (a shared machine's load then weighs on all of them alike). With
    ``--threads 1`` the CPU time is the figure that survives a loaded machine."""
    for fn in runs.values():
        fn()  # warm-up: predictor set-up and first-call allocations are not throughput
    wall = dict.fromkeys(runs, math.inf)
    cpu = dict.fromkeys(runs, math.inf)
    for _ in range(repeat):
        for name, fn in runs.items():
            c, t = time.process_time(), time.perf_counter()
            fn()
            wall[name] = min(wall[name], time.perf_counter() - t)
            cpu[name] = min(cpu[name], time.process_time() - c)
    return wall, cpu


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default=str(ROOT / "src/yolo_detector/models/person_yolov8n.pt"))
    ap.add_argument("--presets", nargs="+", default=["zenmuse_x5s", "mavic_2_enterprise_dual", "zenmuse_z30"])
    ap.add_argument("--downscale", type=float, default=1.0)
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--int8", default=str(ROOT / "src/yolo_detector/models/person_yolov8n_int8.onnx"),
                    help="int8 ONNX model ('' = skip)")
    a = ap.parse_args()
    offline_env.use_threads(a.threads)
    from sahi import AutoDetectionModel
    from sahi.predict import get_sliced_prediction

    from yolo_detector.detector import PersonDetector
    from yolo_detector.tiling import crop_tiles, tile_grid

    ours_pt = PersonDetector(a.model, backend="ultralytics", batch=a.batch, threads=a.threads)
    ours_onnx = PersonDetector(a.model, backend="onnxruntime", batch=a.batch, threads=a.threads)
    ours_int8 = PersonDetector(a.int8, backend="onnxruntime", batch=a.batch, threads=a.threads) if a.int8 else None
    sahi_model = AutoDetectionModel.from_pretrained(model_type="ultralytics", model_path=a.model,
                                                    confidence_threshold=0.5, device="cpu", image_size=512)
    offline_env.use_threads(a.threads)
    ratio = 100.5 / 512  # SAHI's overlap = int(ratio * 512) = 100 px, as ours
    print(f"model {a.model}, batch {a.batch}, downscale {a.downscale}, threads {a.threads or 'all'}")
    print(f"{'preset':26s} {'image':>11s} {'tiles':>5s} {'method':>18s} {'s/img':>7s} {'img/s':>7s} {'tiles/s':>8s} "
          f"{'cpu s':>7s} {'n':>4s}")
    for preset in a.presets:
        img = scene(preset, a.downscale)
        h, w = img.shape[:2]
        tiles = tile_grid(w, h)
        crops = crop_tiles(img, tiles)
        n_tiles = len(tiles)
        out = {}
        runs = {
            "ours/ultralytics": lambda: out.__setitem__("pt", ours_pt.detect(img)),
            "ours/onnxruntime": lambda: out.__setitem__("onnx", ours_onnx.detect(img)),
            "sahi": lambda: out.__setitem__("sahi", get_sliced_prediction(
                img, sahi_model, slice_height=512, slice_width=512, overlap_height_ratio=ratio,
                overlap_width_ratio=ratio, perform_standard_pred=False, postprocess_type="NMS",
                postprocess_match_metric="IOS", postprocess_match_threshold=0.7, verbose=0, batch_size=a.batch)),
            "bare": lambda: ours_pt.detect_tiles(crops),
        }
        if ours_int8 is not None:
            runs["ours/int8"] = lambda: out.__setitem__("int8", ours_int8.detect(img))
        res, cpu = interleaved_best(runs, a.repeat)
        counts = {"ours/ultralytics": len(out["pt"]), "ours/onnxruntime": len(out["onnx"]),
                  "ours/int8": len(out.get("int8", ())), "sahi": len(out["sahi"].object_prediction_list), "bare": -1}
        for k, s in res.items():
            print(f"{preset:26s} {w:5d}x{h:<5d} {n_tiles:5d} {k:>18s} {s:7.2f} {1 / s:7.3f} {n_tiles / s:8.1f} "
                  f"{cpu[k]:7.2f} {counts[k]:4d}")
        print(f"{'':26s} ratios: ours/ultralytics vs sahi {res['sahi'] / res['ours/ultralytics']:.2f}x, "
              f"ours/onnxruntime vs sahi {res['sahi'] / res['ours/onnxruntime']:.2f}x, "
              f"ours/ultralytics time / bare forward time {res['ours/ultralytics'] / res['bare']:.2f}"
              + (f", ours/int8 vs sahi {res['sahi'] / res['ours/int8']:.2f}x" if "ours/int8" in res else ""))
        print(f"{'':26s} CPU-time ratios: ours/onnxruntime vs sahi {cpu['sahi'] / cpu['ours/onnxruntime']:.2f}x"
              + (f", ours/int8 vs sahi {cpu['sahi'] / cpu['ours/int8']:.2f}x, int8 vs float onnxruntime "
                 f"{cpu['ours/onnxruntime'] / cpu['ours/int8']:.2f}x" if "ours/int8" in cpu else ""))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
