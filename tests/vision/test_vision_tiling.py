"""Tiling: full coverage with >= 100 px overlap for the paper's image sizes, exact box mapping."""
import numpy as np
import pytest

from yolo_detector.tiling import (
    axis_starts, crop_tiles, merge_detections, pairwise_overlap, tile_boxes_to_image, tile_grid,
)

PAPER_SIZES = [(5280, 2970), (4056, 3040), (1920, 1080)]


@pytest.mark.parametrize("width,height", PAPER_SIZES + [(512, 512), (513, 700), (300, 200), (1024, 513)])
def test_tiles_cover_every_pixel_with_overlap(width, height):
    tiles = tile_grid(width, height, 512, 100)
    cover = np.zeros((height, width), dtype=np.int32)
    for t in tiles:
        assert 0 <= t.x0 < t.x1 <= width and 0 <= t.y0 < t.y1 <= height
        assert t.x1 - t.x0 == min(512, width) and t.y1 - t.y0 == min(512, height)
        cover[t.y0:t.y1, t.x0:t.x1] += 1
    assert cover.min() >= 1, "some pixel is in no tile"
    # Neighbouring tiles overlap by at least 100 px along each axis.
    for starts, length in ((axis_starts(width), width), (axis_starts(height), height)):
        if length > 512:
            gaps = np.diff(starts)
            assert np.all(512 - gaps >= 100), (starts, length)
            assert starts[0] == 0 and starts[-1] + 512 == length
    # Ids give the position: row-major.
    n_cols = len(axis_starts(width))
    for t in tiles:
        assert t.tile_id == t.row * n_cols + t.col
        assert t.name == f"r{t.row:02d}_c{t.col:02d}"


def test_paper_tile_counts():
    # 5280 wide: 1 + ceil((5280 - 512) / 412) = 13 columns; 2970 high: 1 + ceil(2458 / 412) = 7 rows.
    assert len(tile_grid(5280, 2970)) == 13 * 7
    assert len(tile_grid(4056, 3040)) == 10 * 8
    assert len(tile_grid(1920, 1080)) == 5 * 3


def test_boxes_map_back_exactly():
    rng = np.random.default_rng(3)
    image = rng.integers(0, 255, (2970, 5280, 3), dtype=np.uint8)
    tiles = tile_grid(5280, 2970)
    crops = crop_tiles(image, tiles)
    for t in tiles[::7]:
        # A box drawn in tile pixels lands on the same pixels of the full image.
        bx = np.array([[13.0, 40.0, 77.0, 101.0], [0.0, 0.0, 512.0, 512.0]])
        full = tile_boxes_to_image(bx, t)
        np.testing.assert_array_equal(full[0], [t.x0 + 13, t.y0 + 40, t.x0 + 77, t.y0 + 101])
        x0, y0, x1, y1 = full[0].astype(int)
        np.testing.assert_array_equal(image[y0:y1, x0:x1], crops[t.tile_id][40:101, 13:77])
        np.testing.assert_array_equal(full[1], [t.x0, t.y0, t.x1, t.y1])


def test_small_image_is_padded():
    image = np.full((200, 300, 3), 7, np.uint8)
    tiles = tile_grid(300, 200)
    assert len(tiles) == 1
    crop = crop_tiles(image, tiles)[0]
    assert crop.shape == (512, 512, 3)
    assert np.all(crop[:200, :300] == 7) and np.all(crop[200:] == 114) and np.all(crop[:, 300:] == 114)
    # A box in the padding is clipped to the real image.
    np.testing.assert_array_equal(tile_boxes_to_image(np.array([[250, 150, 400, 300]]), tiles[0])[0], [250, 150, 300, 200])


def test_invalid_arguments():
    with pytest.raises(ValueError):
        tile_grid(0, 100)
    with pytest.raises(ValueError):
        axis_starts(1000, 512, 512)
    with pytest.raises(ValueError):
        crop_tiles(np.zeros((10, 10)), tile_grid(10, 10))


def test_merge_duplicates_across_overlap():
    # One person seen whole in two tiles (same box, slightly shifted) and cut at a tile edge.
    boxes = np.array([
        [400.0, 300.0, 430.0, 330.0],   # whole, tile A
        [400.5, 300.0, 430.0, 330.5],   # whole, tile B (near-identical)
        [400.0, 300.0, 412.0, 330.0],   # cut by tile C's edge: inside the whole box
        [800.0, 300.0, 830.0, 330.0],   # another person
    ])
    scores = np.array([0.9, 0.8, 0.7, 0.6])
    keep = merge_detections(boxes, scores, iou_threshold=0.5, ios_threshold=0.7)
    assert sorted(keep.tolist()) == [0, 3]
    # Different classes are not merged.
    keep = merge_detections(boxes[:2], scores[:2], classes=np.array([0, 1]))
    assert sorted(keep.tolist()) == [0, 1]
    iou, ios = pairwise_overlap(boxes[:1], boxes[2:3])
    assert iou[0, 0] == pytest.approx(12 / 30) and ios[0, 0] == pytest.approx(1.0)
    assert merge_detections(np.zeros((0, 4)), np.zeros(0)).size == 0
