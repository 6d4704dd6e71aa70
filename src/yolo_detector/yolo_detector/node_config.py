"""Parameters of the yolo_detector node (no rclpy): the model, the tiling and the queue."""
from __future__ import annotations

from dataclasses import dataclass, field

from sar_common.parameters import param

from yolo_detector.detector import BACKENDS, DEFAULT_INFERENCE_GSD_CM


@dataclass(frozen=True)
class DetectorNodeConfig:
    uav_id: str = field(default="uav0", metadata=param("UAV id written into DetectionArray.uav_id"))
    model_path: str = field(default="", metadata=param(
        "YOLO model (.pt or .onnx); empty = the shipped person_yolov8n"))
    backend: str = field(default="ultralytics", metadata=param("inference backend", choices=BACKENDS))
    confidence: float = field(default=0.5, metadata=param(
        "detection confidence threshold", min_value=0.0, max_value=1.0))
    iou: float = field(default=0.5, metadata=param("NMS / merge IoU threshold", min_value=0.0, max_value=1.0))
    batch_size: int = field(default=8, metadata=param("tiles per inference batch", min_value=1, max_value=256))
    tile_size: int = field(default=512, metadata=param("tile edge [px]", min_value=32, max_value=4096))
    min_overlap: int = field(default=100, metadata=param(
        "least overlap of neighbouring tiles [px]", min_value=0, max_value=2048))
    inference_gsd_cm: float = field(default=DEFAULT_INFERENCE_GSD_CM, metadata=param(
        "images finer than this nadir GSD [cm/px] are downscaled to it before tiling (0 = never); "
        "the recall table must be measured with the same value", min_value=0.0, max_value=100.0))
    threads: int = field(default=0, metadata=param(
        "CPU threads for inference (0 = all cores)", min_value=0, max_value=256))
    queue_size: int = field(default=2, metadata=param(
        "images waiting for the detector before the oldest is dropped", min_value=1, max_value=100))
    capture_wait: float = field(default=1.0, metadata=param(
        "wall seconds to wait for an image's capture message", min_value=0.0, max_value=60.0))
    publish_debug_image: bool = field(default=True, metadata=param("publish the annotated image"))
    stats_period: float = field(default=10.0, metadata=param(
        "wall seconds between statistics log lines", min_value=0.5, max_value=3600.0))

    def __post_init__(self) -> None:
        if self.min_overlap >= self.tile_size:
            raise ValueError(f"parameter 'min_overlap' ({self.min_overlap}) must be smaller than "
                             f"'tile_size' ({self.tile_size})")
