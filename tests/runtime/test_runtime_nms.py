"""postprocess: NMS by class, multi-label candidates, caps, and the NMS-free top-k of one-to-one heads."""

import numpy as np
import pytest
import torch
from torchvision.ops import box_iou

from gnv2.runtime.nms import postprocess
from gnv2.utils.defaults import load_defaults


def decode(preds, **kw):
    """postprocess at validation's settings (default.yaml), any of them overridden by ``kw``."""
    recipe = load_defaults()
    return postprocess(preds, **{"conf": recipe["conf"], "iou": recipe["iou"], "max_det": recipe["max_det"], **kw})


def raw(boxes_xywh, scores):
    """Build the head's eval output (1, 4+nc, A) from per-anchor boxes and class scores."""
    return torch.cat([torch.tensor(boxes_xywh, dtype=torch.float32),
                      torch.tensor(scores, dtype=torch.float32)], 1).T[None]


def test_boxes_are_converted_to_corners():
    out = decode(raw([[50, 50, 20, 10]], [[0.9]]))[0]
    assert out.tolist() == [[40.0, 45.0, 60.0, 55.0, pytest.approx(0.9), 0.0]]


def test_nms_removes_overlapping_duplicates_within_a_class_only():
    boxes = [[50, 50, 20, 20], [51, 50, 20, 20], [200, 200, 20, 20]]
    same = decode(raw(boxes, [[0.9, 0], [0.8, 0], [0.7, 0]]))[0]
    assert same[:, 4].tolist() == pytest.approx([0.9, 0.7])  # the 0.8 duplicate is gone
    other_class = decode(raw(boxes, [[0.9, 0], [0, 0.8], [0.7, 0]]))[0]
    assert len(other_class) == 3
    agnostic = decode(raw(boxes, [[0.9, 0], [0, 0.8], [0.7, 0]]), agnostic=True)[0]
    assert agnostic[:, 4].tolist() == pytest.approx([0.9, 0.7])


def test_iou_threshold_decides_what_counts_as_a_duplicate():
    boxes = [[50, 50, 20, 20], [56, 50, 20, 20]]  # IoU = 14/26 = 0.54
    assert len(decode(raw(boxes, [[0.9], [0.8]]), iou=0.7)[0]) == 2
    assert len(decode(raw(boxes, [[0.9], [0.8]]), iou=0.5)[0]) == 1


def test_random_output_has_no_same_class_overlaps_and_is_sorted():
    g = torch.Generator().manual_seed(0)
    n, nc = 400, 3
    xy = torch.rand(n, 2, generator=g) * 300
    wh = 10 + torch.rand(n, 2, generator=g) * 60
    preds = torch.cat([xy, wh, torch.rand(n, nc, generator=g)], 1).T[None]
    out = decode(preds, conf=0.2, iou=0.5)[0]
    assert (out[1:, 4] <= out[:-1, 4]).all()
    for c in range(nc):
        b = out[out[:, 5] == c, :4]
        iou = box_iou(b, b).fill_diagonal_(0)
        assert len(b) > 5 and iou.max() <= 0.5


def test_multi_label_keeps_every_class_above_conf():
    scores = [[0.6, 0.5, 0.0001]]
    best = decode(raw([[50, 50, 20, 20]], scores), conf=0.001)[0]
    multi = decode(raw([[50, 50, 20, 20]], scores), conf=0.001, multi_label=True)[0]
    assert best[:, 5].tolist() == [0.0]
    assert multi[:, 5].tolist() == [0.0, 1.0]  # class 2 is below conf
    assert multi[:, 4].tolist() == pytest.approx([0.6, 0.5])


def test_max_det_classes_and_candidate_cap():
    n = 50
    boxes = [[i * 30 + 15, 15, 20, 20] for i in range(n)]  # disjoint
    scores = np.linspace(0.1, 0.9, n)[:, None] * np.array([[1.0, 0.5]])
    out = decode(raw(boxes, scores), max_det=10)[0]
    assert out[:, 4].tolist() == pytest.approx(sorted(scores[:, 0])[::-1][:10])
    only_1 = decode(raw(boxes, scores), classes=[1])[0]
    assert set(only_1[:, 5].tolist()) == {1.0} and len(only_1) == n
    capped = decode(raw(boxes, scores), max_nms=5)[0]
    assert capped[:, 4].tolist() == pytest.approx(sorted(scores[:, 0])[::-1][:5])


def test_end2end_is_topk_over_anchor_class_pairs_without_nms():
    boxes = [[50, 50, 20, 20], [50, 50, 20, 20], [200, 200, 20, 20]]
    scores = [[0.9, 0.85], [0.8, 0.0], [0.0005, 0.3]]
    out = decode(raw(boxes, scores), end2end=True, max_det=3, conf=0.001)[0]
    assert out[:, 4].tolist() == pytest.approx([0.9, 0.85, 0.8])  # identical boxes survive: no NMS
    assert out[:, 5].tolist() == [0.0, 1.0, 0.0]
    assert out[2, :4].tolist() == [40.0, 40.0, 60.0, 60.0]
    many = decode(raw(boxes, scores), end2end=True, max_det=300, conf=0.001)[0]
    assert len(many) == 4  # 0.0 and 0.0005 fail conf


def test_batch_numpy_input_and_empty_images():
    preds = np.zeros((2, 6, 8), dtype=np.float32)
    preds[0, :4, 0] = [10, 10, 4, 4]
    preds[0, 4, 0] = 0.5
    out = decode(preds)
    assert [o.shape for o in out] == [(1, 6), (0, 6)]
    with pytest.raises(ValueError):
        decode(torch.zeros(2, 4, 8))
