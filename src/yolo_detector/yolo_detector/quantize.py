"""int8 ONNX model for the CPU: static quantisation with ONNX Runtime's tools.

The forward pass is the whole cost of tiled detection on a CPU (bench/bench_detector.py),
so speed has to come from the inference: weights int8 per output channel, activations
uint8 per tensor (QDQ format, which ONNX Runtime runs as integer convolutions),
calibrated on rendered tiles by the MinMax ranges. The box decoding at the end of the
YOLOv8 head (the DFL distance-to-box arithmetic and the final concatenation of boxes
and class scores) stays float: there boxes in pixels and scores in [0, 1] share a tensor,
and one scale for both would wreck the scores. A quantised model must be checked for
recall per GSD bin against the float model (``evaluate_detector`` on the same held-out
set) before it flies: the recall table the coverage model uses is the int8 model's own.

    quantize_detector --model src/yolo_detector/models/person_yolov8n.onnx \\
        --calibration .cache/datasets/persons_calib/images/train --out src/yolo_detector/models/person_yolov8n_int8.onnx
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from yolo_detector import offline_env  # noqa: F401 - project-local settings before onnxruntime
from yolo_detector.evaluate import IMAGE_SUFFIXES


class QuantizationError(RuntimeError):
    pass


def _tiles(folder: Path, size: int, limit: int) -> list[np.ndarray]:
    import cv2

    images = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)[:limit]
    if not images:
        raise QuantizationError(f"no calibration images in {folder}")
    out = []
    for p in images:
        bgr = cv2.imread(str(p), cv2.IMREAD_COLOR)
        if bgr is None:
            raise QuantizationError(f"cannot read {p}")
        if bgr.shape[:2] != (size, size):
            bgr = cv2.resize(bgr, (size, size), interpolation=cv2.INTER_AREA)
        # the detector's pre-processing: RGB, NCHW, [0, 1]
        out.append((bgr[..., ::-1].astype(np.float32).transpose(2, 0, 1) / 255.0)[None])
    return out


def head_nodes(model_path: Path) -> list[str]:
    """Nodes after the last convolution of each branch: the box decoding (kept float)."""
    import onnx

    graph = onnx.load(str(model_path)).graph
    last_conv = max(i for i, n in enumerate(graph.node) if n.op_type == "Conv")
    return [n.name for n in graph.node[last_conv + 1:] if n.op_type not in ("Constant",)]


CALIBRATION_METHODS = ("minmax", "percentile", "entropy")


def quantize(model: Path, calibration: Path, out: Path, size: int = 512, limit: int = 64,
             method: str = "minmax", float_stem: bool = False) -> Path:
    """Write the int8 model; ``float_stem`` keeps the first convolution (on the raw image) float."""
    from onnxruntime.quantization import (CalibrationDataReader, CalibrationMethod, QuantFormat, QuantType,
                                          quantize_static)
    from onnxruntime.quantization.shape_inference import quant_pre_process

    class Reader(CalibrationDataReader):
        def __init__(self, tiles: list[np.ndarray], name: str) -> None:
            self._it = iter([{name: t} for t in tiles])

        def get_next(self):
            return next(self._it, None)

    import onnx

    name = onnx.load(str(model)).graph.input[0].name
    out.parent.mkdir(parents=True, exist_ok=True)
    prepared = out.with_suffix(".prep.onnx")
    quant_pre_process(str(model), str(prepared), skip_symbolic_shape=True)
    excluded = head_nodes(prepared)
    if float_stem:
        graph = onnx.load(str(prepared)).graph
        excluded.append(next(n.name for n in graph.node if n.op_type == "Conv"))
    calibrate = {"minmax": CalibrationMethod.MinMax, "percentile": CalibrationMethod.Percentile,
                 "entropy": CalibrationMethod.Entropy}[method]
    try:
        quantize_static(
            str(prepared), str(out), Reader(_tiles(calibration, size, limit), name),
            quant_format=QuantFormat.QDQ, activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8,
            per_channel=True, nodes_to_exclude=excluded, calibrate_method=calibrate,
            extra_options={"ActivationSymmetric": False, "WeightSymmetric": True},
        )
    finally:
        prepared.unlink(missing_ok=True)
    _copy_metadata(model, out)
    return out


def _copy_metadata(src: Path, dst: Path) -> None:
    """Keep the class names (ultralytics' metadata) in the quantised model."""
    import onnx

    a, b = onnx.load(str(src)), onnx.load(str(dst))
    have = {p.key for p in b.metadata_props}
    for p in a.metadata_props:
        if p.key not in have:
            b.metadata_props.add(key=p.key, value=p.value)
    onnx.save(b, str(dst))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", required=True, help="float ONNX model (dynamic batch, square input)")
    ap.add_argument("--calibration", required=True, help="folder of calibration images (tiles)")
    ap.add_argument("--out", required=True)
    ap.add_argument("--size", type=int, default=512)
    ap.add_argument("--limit", type=int, default=64, help="calibration images used")
    ap.add_argument("--method", choices=CALIBRATION_METHODS, default="minmax", help="activation range calibration")
    ap.add_argument("--float-stem", action="store_true", help="keep the first convolution float")
    a = ap.parse_args(argv)
    try:
        path = quantize(Path(a.model), Path(a.calibration), Path(a.out), a.size, a.limit, a.method, a.float_stem)
    except (QuantizationError, OSError, ValueError) as exc:
        print(f"quantize_detector: {exc}", file=sys.stderr)
        return 2
    print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
