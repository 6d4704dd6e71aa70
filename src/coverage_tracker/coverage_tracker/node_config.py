"""Parameters of coverage_node (no rclpy): the UAVs tracked, the coverage model, the
publication and checkpoint periods and the line-of-sight test."""
from __future__ import annotations

from dataclasses import dataclass, field

from sar_common import names
from sar_common.parameters import param

from coverage_tracker.coverage import COVERAGE_MODELS, INDEPENDENT_LOOKS
from coverage_tracker.sensing import DEFAULT_CLEARANCE


@dataclass(frozen=True)
class CoverageNodeConfig:
    uav_ids: tuple[str, ...] = field(default=("uav0",), metadata=param(
        "UAV ids whose captures and odometry are tracked"))
    recall_table: str = field(default="", metadata=param(
        "recall-per-GSD CSV of the detector that produces the "
        "detections ('' = the paper's Table 1, config/recall_paper_table1.csv)"))
    coverage_model: str = field(default=INDEPENDENT_LOOKS, metadata=param(
        "what an image adds to c: independent_looks (-ln(1-p)) or paper_eq2 (p, eq. 2 literally)",
        choices=COVERAGE_MODELS))
    publish_period: float = field(default=5.0, metadata=param(
        "sim seconds between coverage (c) publications (0 = every image)", min_value=0.0, max_value=3600.0))
    run_id: str = field(default="", metadata=param(
        "mission run id; a checkpoint is resumed only for the same id ('' = new id)"))
    checkpoint_path: str = field(default="", metadata=param("checkpoint file (.npz); '' = no checkpoints"))
    checkpoint_period: float = field(default=30.0, metadata=param(
        "sim seconds between checkpoints (0 = after every image)", min_value=0.0, max_value=3600.0))
    occlusion: bool = field(default=True, metadata=param(
        "hide ground points behind terrain (line of sight over the DEM)"))
    ray_step: float = field(default=0.0, metadata=param(
        "ray-marching step along the ground [m] (0 = half a grid cell)", min_value=0.0, max_value=100.0))
    clearance: float = field(default=DEFAULT_CLEARANCE, metadata=param(
        "terrain must rise this far above a sight line to block it [m]", min_value=0.0, max_value=10.0))
    status_heartbeat_period: float = field(default=1.0, metadata=param(
        "wall seconds between repeated status messages (0 = off)", min_value=0.0, max_value=60.0))

    def __post_init__(self) -> None:
        if not self.uav_ids or len(set(self.uav_ids)) != len(self.uav_ids):
            raise ValueError(f"parameter 'uav_ids' must be a non-empty list of distinct ids, got {list(self.uav_ids)}")
        for uav_id in self.uav_ids:
            try:
                names.uav_namespace(uav_id)
            except ValueError as exc:
                raise ValueError(f"parameter 'uav_ids': {exc}") from None
