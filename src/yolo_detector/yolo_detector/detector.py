"""Tiled person detection on full UAV images (no ROS): tiles -> batched YOLO -> merged boxes.

Backends: ``ultralytics`` (any ultralytics ``.pt`` or ``.onnx`` model through
``ultralytics.YOLO``) and ``onnxruntime`` (an exported ``.onnx`` run directly, with the
same pre-processing and the same greedy NMS as ultralytics, so the boxes agree).

Images are RGB ``(H, W, 3)`` uint8 arrays. Tiles are 512 x 512 with >= 100 px overlap
(``tiling``); per-tile NMS, then class-wise merging across overlaps on the full image.

GSD-normalised inference: an image whose ground sampling distance (given by the caller)
is finer than ``inference_gsd_cm`` is first downscaled to it (area interpolation), and the
boxes are scaled back. People seen at 0.5-2 cm/px are hundreds of pixels tall, larger
than most of what the model was trained on; at 2.5 cm/px it finds more of them (recall
0.5-1.0 cm/px 0.40 -> 0.60, 1.0-2.5 cm/px 0.78 -> 0.84 on 140 held-out renders, seeds
40-41, used for this choice only), and a finer image costs fewer tiles. Coarser images
are untouched. The recall table must be measured with the same setting
(``evaluate_detector --inference-gsd``).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from yolo_detector import offline_env  # noqa: F401 - must precede ultralytics/onnxruntime imports
from yolo_detector.tiling import (
    DEFAULT_MIN_OVERLAP, DEFAULT_TILE, crop_tiles, merge_detections, tile_boxes_to_image, tile_grid,
)

BACKENDS = ("ultralytics", "onnxruntime")
MAX_DET_PER_TILE = 300
DEFAULT_INFERENCE_GSD_CM = 2.5   # finer images are downscaled to this GSD first (0: never)


def default_model_path() -> Path:
    """The shipped model: installed share dir, else the source tree."""
    name = "person_yolov8n.pt"
    try:
        from ament_index_python.packages import get_package_share_directory

        p = Path(get_package_share_directory("yolo_detector")) / "models" / name
        if p.is_file():
            return p
    except Exception:  # noqa: BLE001 - not installed / no ament index
        pass
    return Path(__file__).resolve().parent.parent / "models" / name


class DetectorError(RuntimeError):
    """A model that cannot be loaded or an image that cannot be processed."""


@dataclass
class Detections:
    boxes: np.ndarray                 # (n, 4) x_min, y_min, x_max, y_max [px, full image]
    scores: np.ndarray                # (n,)
    classes: np.ndarray               # (n,) int
    names: dict = field(default_factory=dict)
    tiles: int = 0
    seconds: float = 0.0
    scale: float = 1.0                # the image was detected at this fraction of its size

    def __len__(self) -> int:
        return int(self.scores.size)

    def class_name(self, c: int) -> str:
        return str(self.names.get(int(c), str(int(c))))


def validate_image(image) -> np.ndarray:
    """Check an image array: (H, W, 3) uint8 (gray and RGBA are converted); clear errors otherwise."""
    if not isinstance(image, np.ndarray):
        raise DetectorError(f"image must be a numpy array, got {type(image).__name__}")
    if image.size == 0:
        raise DetectorError(f"image is empty (shape {image.shape})")
    if image.ndim == 2:
        image = np.repeat(image[..., None], 3, axis=2)
    if image.ndim != 3 or image.shape[2] not in (3, 4):
        raise DetectorError(f"image must be (H, W, 3) RGB, got shape {image.shape}")
    if image.shape[2] == 4:
        image = image[..., :3]
    if image.dtype != np.uint8:
        if image.dtype == np.uint16:
            image = (image >> 8).astype(np.uint8)
        elif np.issubdtype(image.dtype, np.floating) and np.isfinite(image).all() and image.max() <= 1.0:
            image = (image * 255.0 + 0.5).astype(np.uint8)
        else:
            raise DetectorError(f"image must be uint8 (or uint16 / float in [0, 1]), got {image.dtype}")
    return np.ascontiguousarray(image)


def _nms(boxes: np.ndarray, scores: np.ndarray, classes: np.ndarray, iou: float) -> np.ndarray:
    """Greedy class-wise NMS (same as torchvision.ops.batched_nms), at most MAX_DET_PER_TILE."""
    keep = merge_detections(boxes, scores, classes, iou_threshold=iou, ios_threshold=1.01)
    return keep[:MAX_DET_PER_TILE]


class _UltralyticsBackend:
    def __init__(self, path: Path, imgsz: int, threads: int | None):
        offline_env.use_threads(threads)
        try:
            from ultralytics import YOLO
        except ImportError as exc:  # pragma: no cover - dependency missing
            raise DetectorError(f"ultralytics is not installed ({exc}); use backend 'onnxruntime'") from exc
        offline_env.use_threads(threads)
        try:
            self.model = YOLO(str(path), task="detect")
        except Exception as exc:  # noqa: BLE001 - ultralytics raises many types
            raise DetectorError(f"cannot load model {path}: {exc}") from exc
        self.imgsz = imgsz
        names = getattr(self.model, "names", None) or {0: "person"}
        self.names = dict(names) if isinstance(names, dict) else dict(enumerate(names))

    def __call__(self, tiles: np.ndarray, conf: float, iou: float, batch: int):
        # ultralytics takes numpy images as BGR (cv2 order); a list source is one batch, so chunk it.
        results = []
        for s in range(0, len(tiles), max(1, batch)):
            results += self.model.predict([t[..., ::-1] for t in tiles[s:s + batch]], imgsz=self.imgsz, conf=conf,
                                          iou=iou, verbose=False, device="cpu", max_det=MAX_DET_PER_TILE)
        out = []
        for r in results:
            b = r.boxes
            out.append((b.xyxy.cpu().numpy().astype(float), b.conf.cpu().numpy().astype(float),
                        b.cls.cpu().numpy().astype(int)))
        return out


class _OnnxBackend:
    def __init__(self, path: Path, imgsz: int, threads: int | None):
        try:
            import onnxruntime as ort
        except ImportError as exc:  # pragma: no cover
            raise DetectorError(f"onnxruntime is not installed ({exc})") from exc
        opts = ort.SessionOptions()
        if threads:
            opts.intra_op_num_threads = int(threads)
        try:
            self.session = ort.InferenceSession(str(path), sess_options=opts, providers=["CPUExecutionProvider"])
        except Exception as exc:  # noqa: BLE001
            raise DetectorError(f"cannot load ONNX model {path}: {exc}") from exc
        inp = self.session.get_inputs()[0]
        self.input_name = inp.name
        self.imgsz = imgsz
        shape = inp.shape
        if isinstance(shape[2], int) and shape[2] != imgsz:
            raise DetectorError(f"ONNX model {path} takes {shape[2]} px inputs, not {imgsz}")
        self.fixed_batch = shape[0] if isinstance(shape[0], int) else None
        meta = self.session.get_modelmeta().custom_metadata_map
        self.names = {0: "person"}
        if "names" in meta:
            import ast

            try:
                self.names = {int(k): str(v) for k, v in ast.literal_eval(meta["names"]).items()}
            except (ValueError, SyntaxError):
                pass

    def __call__(self, tiles: np.ndarray, conf: float, iou: float, batch: int):
        out = []
        step = self.fixed_batch or max(1, batch)
        for s in range(0, len(tiles), step):
            chunk = tiles[s:s + step]
            n = len(chunk)
            x = chunk.astype(np.float32).transpose(0, 3, 1, 2) / 255.0  # RGB, NCHW, [0, 1]
            if self.fixed_batch and n < self.fixed_batch:
                x = np.concatenate([x, np.zeros((self.fixed_batch - n,) + x.shape[1:], np.float32)])
            pred = self.session.run(None, {self.input_name: np.ascontiguousarray(x)})[0]  # (b, 4 + nc, N)
            for p in pred[:n]:
                p = p.T
                cls_scores = p[:, 4:]
                cls = cls_scores.argmax(axis=1)
                score = cls_scores[np.arange(len(cls)), cls]
                m = score > conf
                xywh, score, cls = p[m, :4], score[m], cls[m]
                boxes = np.column_stack((xywh[:, 0] - xywh[:, 2] / 2, xywh[:, 1] - xywh[:, 3] / 2,
                                         xywh[:, 0] + xywh[:, 2] / 2, xywh[:, 1] + xywh[:, 3] / 2))
                keep = _nms(boxes, score, cls, iou)
                out.append((boxes[keep].astype(float), score[keep].astype(float), cls[keep].astype(int)))
        return out


class PersonDetector:
    """Tiled YOLO detector for full-resolution aerial images."""

    def __init__(self, model_path: str | Path | None = None, *, backend: str = "ultralytics",
                 confidence: float = 0.5, iou: float = 0.5, batch: int = 8, tile: int = DEFAULT_TILE,
                 min_overlap: int = DEFAULT_MIN_OVERLAP, merge_ios: float = 0.7, threads: int | None = None,
                 inference_gsd_cm: float = DEFAULT_INFERENCE_GSD_CM):
        if backend not in BACKENDS:
            raise DetectorError(f"unknown backend {backend!r}; use one of {', '.join(BACKENDS)}")
        if not (np.isfinite(inference_gsd_cm) and inference_gsd_cm >= 0.0):
            raise DetectorError(f"inference_gsd_cm must be >= 0 (0: off), got {inference_gsd_cm}")
        self.inference_gsd_cm = float(inference_gsd_cm)
        for label, v in (("confidence", confidence), ("iou", iou), ("merge_ios", merge_ios)):
            if not (np.isfinite(v) and 0.0 <= v <= 1.0):
                raise DetectorError(f"{label} must be in [0, 1], got {v}")
        if int(batch) < 1:
            raise DetectorError(f"batch must be >= 1, got {batch}")
        path = Path(model_path) if model_path else default_model_path()
        if not path.is_file():
            raise DetectorError(f"model file not found: {path}")
        if backend == "onnxruntime" and path.suffix != ".onnx":
            onnx = path.with_suffix(".onnx")
            if not onnx.is_file():
                raise DetectorError(f"backend onnxruntime needs an .onnx model; {onnx} not found")
            path = onnx
        self.model_path = path
        self.backend_name = backend
        self.confidence, self.iou, self.batch = float(confidence), float(iou), int(batch)
        self.tile, self.min_overlap, self.merge_ios = int(tile), int(min_overlap), float(merge_ios)
        cls = _UltralyticsBackend if backend == "ultralytics" else _OnnxBackend
        self._backend = cls(path, self.tile, threads)
        self.names = self._backend.names

    def recall_settings(self) -> dict[str, float | int]:
        """The settings that change recall, by the node's parameter names
        (``coverage_tracker.recall.RECALL_DETECTOR_SETTINGS``): a recall table records them."""
        return {"confidence": self.confidence, "iou": self.iou, "tile_size": self.tile,
                "min_overlap": self.min_overlap, "inference_gsd_cm": self.inference_gsd_cm}

    def detect_tiles(self, tiles: np.ndarray):
        """Raw per-tile detections of a stack of RGB tiles ``(n, tile, tile, 3)``."""
        return self._backend(tiles, self.confidence, self.iou, self.batch)

    def inference_scale(self, gsd_cm: float | None) -> float:
        """The fraction of its size an image of (nadir) GSD ``gsd_cm`` is detected at: 1
        unless it is finer than ``inference_gsd_cm`` (unknown or non-finite GSD: 1)."""
        if gsd_cm is None or not (np.isfinite(gsd_cm) and gsd_cm > 0.0) or gsd_cm >= self.inference_gsd_cm:
            return 1.0
        return float(gsd_cm) / self.inference_gsd_cm

    def detect(self, image, gsd_cm: float | None = None) -> Detections:
        """Detections of one RGB image in full-image pixel coordinates; ``gsd_cm``, the
        image's GSD where known, selects GSD-normalised inference (module docstring)."""
        t0 = time.perf_counter()
        image = validate_image(image)
        full_h, full_w = image.shape[:2]
        scale = self.inference_scale(gsd_cm)
        if scale < 1.0:
            import cv2

            size = (max(1, round(full_w * scale)), max(1, round(full_h * scale)))
            image = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
        h, w = image.shape[:2]
        tiles = tile_grid(w, h, self.tile, self.min_overlap)
        crops = crop_tiles(image, tiles, self.tile)
        per_tile = self.detect_tiles(crops)
        all_b, all_s, all_c = [], [], []
        for t, (b, s, c) in zip(tiles, per_tile):
            if len(s):
                all_b.append(tile_boxes_to_image(b, t))
                all_s.append(s)
                all_c.append(c)
        if all_b:
            boxes, scores, classes = np.concatenate(all_b), np.concatenate(all_s), np.concatenate(all_c)
            keep = merge_detections(boxes, scores, classes, self.iou, self.merge_ios)
            boxes, scores, classes = boxes[keep], scores[keep], classes[keep]
        else:
            boxes, scores, classes = np.zeros((0, 4)), np.zeros(0), np.zeros(0, dtype=int)
        if (w, h) != (full_w, full_h):
            boxes = boxes * np.array([full_w / w, full_h / h, full_w / w, full_h / h])
        return Detections(boxes, scores, classes, self.names, len(tiles), time.perf_counter() - t0,
                          w / full_w)


def draw_detections(image: np.ndarray, det: Detections, colour=(255, 0, 255)) -> np.ndarray:
    """A copy of an RGB image with the boxes and scores drawn (debug output)."""
    import cv2

    out = np.ascontiguousarray(image.copy())
    thick = max(1, int(round(max(image.shape[:2]) / 800)))
    for (x0, y0, x1, y1), s in zip(det.boxes, det.scores):
        cv2.rectangle(out, (int(x0), int(y0)), (int(np.ceil(x1)), int(np.ceil(y1))), colour, thick)
        cv2.putText(out, f"{s:.2f}", (int(x0), max(int(y0) - 3, 10)), cv2.FONT_HERSHEY_SIMPLEX,
                    0.4 * thick, colour, thick)
    return out
