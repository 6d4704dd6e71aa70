"""What the simulated vehicles meet in the world, without ROS: the ground under them and
the camera's capture schedule. sim_uav's node and the in-process core loop
(:mod:`sar_mission.core_loop`) both step the vehicles with these.
"""
from __future__ import annotations

import math

import numpy as np

from sar_common.grid import GridSpec

# Ground contact is only sampled when a vehicle is near the highest terrain of its
# neighbourhood (blocks of TERRAIN_BLOCK cells): sampling every step costs more than a step.
TERRAIN_BLOCK = 8
GROUND_MARGIN = 20.0     # [m] far more than one step of the fastest descent


def terrain_block_max(values: np.ndarray) -> list[list[float]]:
    """Highest terrain over each TERRAIN_BLOCK^2-cell block and its 8 neighbours (NaN-free);
    nested lists, since indexing them per step is cheaper than indexing an array."""
    h, w = values.shape
    b = TERRAIN_BLOCK
    padded = np.full((-(-h // b) * b, -(-w // b) * b), -np.inf)
    padded[:h, :w] = np.where(np.isfinite(values), values, -np.inf)
    blocks = padded.reshape(padded.shape[0] // b, b, padded.shape[1] // b, b).max(axis=(1, 3))
    grown = np.pad(blocks, 1, constant_values=-np.inf)
    near = np.max([grown[i:i + blocks.shape[0], j:j + blocks.shape[1]] for i in range(3) for j in range(3)], axis=0)
    return near.tolist()


def ground_height(grid: GridSpec, values: np.ndarray, block_max: list[list[float]],
                  x: float, y: float, z: float = math.inf) -> float:
    """Terrain height under (x, y); -inf where unknown, or where ``z`` is so far above
    every terrain nearby (``block_max`` of :func:`terrain_block_max`) that the ground
    cannot be reached within a step."""
    if z < math.inf:
        rows, cols = len(block_max), len(block_max[0])
        r = min(max(int((y - grid.origin_y) / grid.resolution) // TERRAIN_BLOCK, 0), rows - 1)
        c = min(max(int((x - grid.origin_x) / grid.resolution) // TERRAIN_BLOCK, 0), cols - 1)
        if z > block_max[r][c] + GROUND_MARGIN:
            return -math.inf
    h = float(grid.sample_bilinear(values, x, y))
    return h if math.isfinite(h) else -math.inf


def due_captures(next_capture: int, interval_ns: int, now_ns: int) -> range:
    """Indices j of the captures due by ``now_ns``, from ``next_capture`` on: the camera
    exposes at the exact multiples ``j * interval_ns`` (integer nanoseconds, no drift)."""
    return range(next_capture, now_ns // interval_ns + 1)
