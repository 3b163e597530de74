"""The train pipeline's one-warp paths against the two-step pictures they replace, on solid rectangles.

mosaic_sample pastes only the window of the 2S canvas its warp reads and folds the paste offset into that
warp; single_sample folds the letterbox padding into it. Both must give the two-step result (paste or pad
the whole picture, then warp it), and their boxes must be the warp of each rectangle's corners.
"""

import cv2
import numpy as np
import pytest
from augment_paint_helpers import check_boxes_on_paint, hue_colours, painted_region, paint_boxes, \
    random_disjoint_boxes

from gnv2.augment.geometry import affine_matrix, letterbox, random_affine, source_window, warp_image
from gnv2.augment.mosaic import mosaic4, mosaic_centre
from gnv2.augment.pipeline import mosaic_sample, resolve_hyp, single_sample
from gnv2.utils.boxes import clip_boxes

SIZE, K = 160, 12  # output size; colours: 4 tiles x 3 rectangles
WARPS = {"affine": {"degrees": 15.0, "translate": 0.1, "scale": 0.5, "shear": 5.0, "perspective": 0.0},
         "perspective": {"degrees": 10.0, "translate": 0.1, "scale": 0.3, "shear": 3.0, "perspective": 0.0005}}


def _tiles():
    """load(i) for 4 black images of different shapes (long side SIZE) with 3 solid rectangles each."""
    rng = np.random.default_rng(0)
    items = []
    for t, shape in enumerate([(160, 120), (100, 160), (160, 160), (130, 150)]):
        boxes = random_disjoint_boxes(rng, shape, 3, 18, 40)
        classes = np.arange(3 * t, 3 * t + 3, dtype=np.int64)
        items.append((paint_boxes(shape, boxes, classes, K), boxes, classes))
    return lambda i: items[i]


def _two_step_mosaic(load, index, n, rng, size, hyp):
    """The whole 2S canvas pasted, then warped: the picture mosaic_sample's one warp must reproduce."""
    others = rng.integers(0, n, 3)
    tiles = [load(int(j)) for j in (index, *others)]
    canvas, boxes, classes = mosaic4(tiles, size, mosaic_centre(rng, size))
    return canvas, random_affine(canvas, boxes, classes, rng, size, hyp)


def _colour_pixels(image, c):
    """(x, y) of the pixels whose hue is colour ``c``'s (saturated, bright: no background or pad)."""
    _, hues = hue_colours(K)
    hsv = cv2.cvtColor(image, cv2.COLOR_BGR2HSV).astype(int)
    d = np.abs(hsv[..., 0] - hues[c])
    ys, xs = np.nonzero((np.minimum(d, 180 - d) <= max(2, 90 // K)) & (hsv[..., 1] > 90) & (hsv[..., 2] > 60))
    return xs, ys


def _corner_boxes(canvas, classes, matrix, size):
    """Each rectangle found by its colour on the full canvas, its 4 corners moved by ``matrix``: the
    enclosing box, clipped to the output (computed here without the pipeline's box code)."""
    out = []
    for c in classes:
        x1, y1, x2, y2 = painted_region(canvas, int(c), K)
        corners = np.array([[x1, y1, 1], [x2, y1, 1], [x1, y2, 1], [x2, y2, 1]], np.float64) @ matrix.T
        xy = corners[:, :2] / corners[:, 2:]
        out.append([*xy.min(0), *xy.max(0)])
    return clip_boxes(np.array(out).reshape(-1, 4), (size, size))


def _distinct_tile_seeds(count):
    """Seeds whose mosaic uses 4 different tiles, so that every colour is one rectangle."""
    seeds = [s for s in range(200) if len({s % 4, *np.random.default_rng(s).integers(0, 4, 3).tolist()}) == 4]
    return seeds[:count]


@pytest.mark.parametrize("warp", sorted(WARPS))
@pytest.mark.parametrize("seed", _distinct_tile_seeds(5))
def test_one_warp_mosaic_equals_paste_then_warp_and_boxes_are_the_moved_corners(warp, seed):
    load, hyp = _tiles(), resolve_hyp(WARPS[warp])
    image, boxes, classes = mosaic_sample(load, seed % 4, 4, np.random.default_rng(seed), SIZE, hyp)
    canvas, (ref_image, ref_boxes, ref_classes) = _two_step_mosaic(load, seed % 4, 4, np.random.default_rng(seed),
                                                                    SIZE, hyp)
    assert image.shape == (SIZE, SIZE, 3) and len(boxes) >= 1
    assert np.abs(image.astype(int) - ref_image.astype(int)).max() <= 1  # same warp up to fixed-point rounding
    np.testing.assert_array_equal(classes, ref_classes)
    np.testing.assert_allclose(boxes, ref_boxes, atol=1e-4)

    rng = np.random.default_rng(seed)  # the same draws, in the pipeline's order: partners, centre, warp
    rng.integers(0, 4, 3), mosaic_centre(rng, SIZE)
    matrix, _ = affine_matrix(rng, (2 * SIZE, 2 * SIZE), (SIZE, SIZE), *(hyp[k] for k in
                              ("degrees", "translate", "scale", "shear", "perspective")))
    np.testing.assert_allclose(boxes, _corner_boxes(canvas, classes, matrix, SIZE), atol=1.5)
    for box, c in zip(boxes, classes):  # a kept rectangle's pixels fill its box, none lies outside
        xs, ys = _colour_pixels(image, int(c))
        assert len(xs) > 0, f"rectangle {c} kept but not visible"
        extent = np.array([xs.min(), ys.min(), xs.max() + 1, ys.max() + 1], np.float64)
        assert np.all(extent[:2] >= box[:2] - 1.5) and np.all(extent[2:] <= box[2:] + 1.5), (c, box, extent)
        if box[0] > 0.5 and box[1] > 0.5 and box[2] < SIZE - 0.5 and box[3] < SIZE - 0.5:  # not cut by the frame
            np.testing.assert_allclose(extent, box, atol=2.0)
    check_boxes_on_paint(image, boxes, classes, K, min_side=20)


@pytest.mark.parametrize("index", range(4))
def test_one_warp_single_image_equals_letterbox_then_warp(index):
    load, hyp = _tiles(), resolve_hyp(WARPS["affine"])
    image, boxes, classes = single_sample(load, index, np.random.default_rng(index), SIZE, hyp)
    padded, padded_boxes, _, _ = letterbox(*load(index)[:2], SIZE)
    ref_image, ref_boxes, ref_classes = random_affine(padded, padded_boxes, load(index)[2],
                                                      np.random.default_rng(index), SIZE, hyp)
    assert np.abs(image.astype(int) - ref_image.astype(int)).max() <= 1
    np.testing.assert_array_equal(classes, ref_classes)
    np.testing.assert_allclose(boxes, ref_boxes, atol=1e-4)
    check_boxes_on_paint(image, boxes, classes, K, min_side=20)


@pytest.mark.parametrize("seed", range(8))
def test_source_window_holds_every_pixel_the_warp_reads(seed):
    rng = np.random.default_rng(seed)
    canvas = rng.integers(0, 256, (2 * SIZE, 2 * SIZE, 3), dtype=np.uint8)
    hyp = WARPS["perspective" if seed % 2 else "affine"]
    matrix, _ = affine_matrix(rng, (2 * SIZE, 2 * SIZE), (SIZE, SIZE), *(hyp[k] for k in
                              ("degrees", "translate", "scale", "shear", "perspective")))
    x1, y1, x2, y2 = source_window(matrix, (SIZE, SIZE), (2 * SIZE, 2 * SIZE))
    assert 0 <= x1 < x2 <= 2 * SIZE and 0 <= y1 < y2 <= 2 * SIZE
    poisoned = canvas.copy()  # what lies outside the window must not matter
    poisoned[:y1], poisoned[y2:], poisoned[:, :x1], poisoned[:, x2:] = 0, 0, 0, 0
    full = warp_image(canvas, matrix, (SIZE, SIZE))
    np.testing.assert_array_equal(warp_image(poisoned, matrix, (SIZE, SIZE)), full)
    shift = np.array([[1, 0, x1], [0, 1, y1], [0, 0, 1]], np.float64)
    window = warp_image(np.ascontiguousarray(canvas[y1:y2, x1:x2]), matrix @ shift, (SIZE, SIZE))
    assert np.abs(window.astype(int) - full.astype(int)).max() <= 1
