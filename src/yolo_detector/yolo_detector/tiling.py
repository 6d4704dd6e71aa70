"""Image tiling for small-object detection (the paper's 512 x 512 scheme) and box merging.

An image of ``W x H`` pixels is cut into a grid of ``tile x tile`` windows. Along each
axis the fewest windows are used whose consecutive overlap is at least ``min_overlap``
pixels; the windows are spread evenly so that the first starts at 0 and the last ends at
the image edge (every pixel is covered, overlaps differ by at most one pixel). An image
side shorter than a tile gets one window that is padded to the tile size.

Each tile's id ``row * n_cols + col`` and its ``(row, col)`` give its position; its
``(x0, y0)`` offset maps tile-pixel boxes back to the image exactly (integer shift).

Duplicates across overlaps are merged by greedy NMS on the full image with two tests:
IoU (the same person seen whole in two tiles) and intersection over the smaller box
(a person cut by one tile's edge and seen whole in its neighbour).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

DEFAULT_TILE = 512
DEFAULT_MIN_OVERLAP = 100
PAD_VALUE = 114  # grey letterbox value that ultralytics pads with


@dataclass(frozen=True)
class Tile:
    """One window of an image: pixel columns ``[x0, x1)`` and rows ``[y0, y1)``."""

    tile_id: int
    row: int
    col: int
    x0: int
    y0: int
    x1: int
    y1: int

    @property
    def name(self) -> str:
        return f"r{self.row:02d}_c{self.col:02d}"


def axis_starts(length: int, tile: int = DEFAULT_TILE, min_overlap: int = DEFAULT_MIN_OVERLAP) -> list[int]:
    """Window start offsets along one image axis of ``length`` pixels."""
    if int(length) < 1:
        raise ValueError(f"image side must be >= 1 px, got {length}")
    if int(tile) < 1:
        raise ValueError(f"tile size must be >= 1 px, got {tile}")
    if not (0 <= int(min_overlap) < int(tile)):
        raise ValueError(f"min_overlap must be in [0, tile) = [0, {tile}), got {min_overlap}")
    length, tile, min_overlap = int(length), int(tile), int(min_overlap)
    if length <= tile:
        return [0]
    stride = tile - min_overlap
    n = 1 + math.ceil((length - tile) / stride)
    span = length - tile
    # Even spread; the rounded stride never exceeds ``stride`` because span/(n-1) <= stride.
    return [int(round(i * span / (n - 1))) for i in range(n)]


def tile_grid(
    width: int, height: int, tile: int = DEFAULT_TILE, min_overlap: int = DEFAULT_MIN_OVERLAP
) -> list[Tile]:
    """All tiles of a ``width x height`` image, row-major (top to bottom, left to right)."""
    xs = axis_starts(width, tile, min_overlap)
    ys = axis_starts(height, tile, min_overlap)
    tiles = []
    for r, y0 in enumerate(ys):
        for c, x0 in enumerate(xs):
            tiles.append(
                Tile(r * len(xs) + c, r, c, x0, y0, min(x0 + tile, int(width)), min(y0 + tile, int(height)))
            )
    return tiles


def crop_tiles(image: np.ndarray, tiles: list[Tile], tile: int = DEFAULT_TILE) -> np.ndarray:
    """Stack of the tiles' pixels, shape ``(n, tile, tile, C)``; short tiles are padded bottom/right."""
    if image.ndim != 3:
        raise ValueError(f"expected an (H, W, C) image, got shape {image.shape}")
    out = np.full((len(tiles), tile, tile, image.shape[2]), PAD_VALUE, dtype=image.dtype)
    for i, t in enumerate(tiles):
        out[i, : t.y1 - t.y0, : t.x1 - t.x0] = image[t.y0 : t.y1, t.x0 : t.x1]
    return out


def tile_boxes_to_image(boxes: np.ndarray, t: Tile) -> np.ndarray:
    """Boxes ``(n, 4)`` ``x_min, y_min, x_max, y_max`` in tile pixels -> image pixels, clipped to the tile."""
    b = np.asarray(boxes, dtype=float).reshape(-1, 4).copy()
    b[:, [0, 2]] = np.clip(b[:, [0, 2]], 0.0, t.x1 - t.x0) + t.x0
    b[:, [1, 3]] = np.clip(b[:, [1, 3]], 0.0, t.y1 - t.y0) + t.y0
    return b


def _area(b: np.ndarray) -> np.ndarray:
    return np.clip(b[..., 2] - b[..., 0], 0, None) * np.clip(b[..., 3] - b[..., 1], 0, None)


def pairwise_overlap(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(IoU, intersection over the smaller box) between box sets ``(n, 4)`` and ``(m, 4)``."""
    a = np.asarray(a, dtype=float).reshape(-1, 4)
    b = np.asarray(b, dtype=float).reshape(-1, 4)
    lt = np.maximum(a[:, None, :2], b[None, :, :2])
    rb = np.minimum(a[:, None, 2:], b[None, :, 2:])
    wh = np.clip(rb - lt, 0, None)
    inter = wh[..., 0] * wh[..., 1]
    aa, ab = _area(a)[:, None], _area(b)[None, :]
    with np.errstate(invalid="ignore", divide="ignore"):
        iou = np.where(inter > 0, inter / (aa + ab - inter), 0.0)
        ios = np.where(inter > 0, inter / np.minimum(aa, ab), 0.0)
    return iou, ios


def merge_detections(
    boxes: np.ndarray,
    scores: np.ndarray,
    classes: np.ndarray | None = None,
    iou_threshold: float = 0.5,
    ios_threshold: float = 0.7,
) -> np.ndarray:
    """Indices of the boxes kept by class-wise greedy NMS (highest score first).

    A box is suppressed by a better-scored one of the same class if their IoU exceeds
    ``iou_threshold`` or the intersection covers more than ``ios_threshold`` of the
    smaller box (a person cut at a tile edge).
    """
    b = np.asarray(boxes, dtype=float).reshape(-1, 4)
    s = np.asarray(scores, dtype=float).reshape(-1)
    if b.shape[0] != s.shape[0]:
        raise ValueError(f"{b.shape[0]} boxes but {s.shape[0]} scores")
    c = np.zeros(len(s), dtype=int) if classes is None else np.asarray(classes).reshape(-1)
    if len(s) == 0:
        return np.zeros(0, dtype=int)
    order = np.argsort(-s, kind="stable")
    iou, ios = pairwise_overlap(b, b)
    dup = ((iou > iou_threshold) | (ios > ios_threshold)) & (c[:, None] == c[None, :])
    suppressed = np.zeros(len(s), dtype=bool)
    keep = []
    for i in order:
        if suppressed[i]:
            continue
        keep.append(i)
        suppressed |= dup[i]
    return np.asarray(keep, dtype=int)
