"""CIoU, DFL, target padding and the v8 / v10 detection losses on real tensors."""

import torch
import torch.nn.functional as F
from torchvision.ops import complete_box_iou_loss

from gnv2.models import build_model
from gnv2.train.iou import ciou
from gnv2.train.loss import (DetectionLoss, DualAssignmentLoss, build_loss, distribution_focal_loss, loss_settings,
                             pad_targets)
from gnv2.utils.defaults import load_defaults

RECIPE = loss_settings(load_defaults())  # the default gains 7.5 / 0.5 / 1.5, top-k 10, alpha 0.5, beta 6


def v8_loss(nc, **kw):
    return DetectionLoss(nc=nc, stride=[8, 16, 32], **dict(RECIPE, **kw))


def test_ciou_equals_torchvision_complete_iou():
    g = torch.Generator().manual_seed(0)
    xy = torch.rand(200, 2, generator=g) * 50
    b1 = torch.cat((xy, xy + torch.rand(200, 2, generator=g) * 40 + 1), 1)
    xy = torch.rand(200, 2, generator=g) * 50
    b2 = torch.cat((xy, xy + torch.rand(200, 2, generator=g) * 40 + 1), 1)
    expected = 1 - complete_box_iou_loss(b1, b2, reduction="none", eps=1e-7)
    torch.testing.assert_close(ciou(b1, b2), expected, atol=2e-4, rtol=1e-4)
    assert torch.allclose(ciou(b1, b1), torch.ones(200), atol=1e-5)


def test_pad_targets_groups_rows_by_image():
    t = torch.tensor([[2, 1, 0, 0, 5, 5], [0, 0, 1, 1, 2, 2], [2, 0, 3, 3, 9, 9], [0, 1, 4, 4, 8, 8.0]])
    labels, boxes, mask = pad_targets(t, 4)
    assert labels.shape == (4, 2) and mask.tolist() == [[True, True], [False, False], [True, True], [False, False]]
    assert labels[0].tolist() == [0, 1] and labels[2].tolist() == [1, 0]
    assert boxes[2, 1].tolist() == [3, 3, 9, 9]


def test_dfl_is_cross_entropy_on_neighbouring_bins():
    logits = torch.randn(5, 4, 16)
    on_bin = torch.full((5, 4), 3.0)
    expected = F.cross_entropy(logits.view(-1, 16), torch.full((20,), 3), reduction="none").view(5, 4).mean(-1, True)
    torch.testing.assert_close(distribution_focal_loss(logits, on_bin), expected)
    between = torch.full((5, 4), 3.25)
    ce3 = F.cross_entropy(logits.view(-1, 16), torch.full((20,), 3), reduction="none").view(5, 4)
    ce4 = F.cross_entropy(logits.view(-1, 16), torch.full((20,), 4), reduction="none").view(5, 4)
    torch.testing.assert_close(distribution_focal_loss(logits, between), (0.75 * ce3 + 0.25 * ce4).mean(-1, True))


def _maps(bs, nc, size=64, strides=(8, 16, 32), seed=0):
    g = torch.Generator().manual_seed(seed)
    return [torch.randn(bs, 64 + nc, size // s, size // s, generator=g) * 0.1 for s in strides]


def test_loss_falls_when_fitting_maps_and_decodes_to_the_box():
    targets = torch.tensor([[0, 1, 8.0, 12.0, 40.0, 52.0], [1, 0, 20.0, 4.0, 60.0, 30.0]])
    loss_fn = v8_loss(2)
    maps = [m.requires_grad_() for m in _maps(2, 2)]
    opt = torch.optim.Adam(maps, lr=0.05)
    first = None
    for _ in range(60):
        total, parts = loss_fn(maps, targets)
        first = parts.clone() if first is None else first
        opt.zero_grad()
        total.backward()
        opt.step()
    assert float(parts.sum()) < 0.4 * float(first.sum())
    assert all(float(parts[k]) < float(first[k]) for k in range(3))  # box, cls and dfl all improve


def test_empty_targets_give_zero_box_loss_and_gradients():
    loss_fn = v8_loss(3)
    maps = [m.requires_grad_() for m in _maps(2, 3)]
    total, parts = loss_fn(maps, torch.zeros(0, 6))
    total.backward()
    assert float(parts[0]) == 0.0 and float(parts[2]) == 0.0 and float(parts[1]) > 0
    assert maps[0].grad is not None and torch.isfinite(maps[0].grad).all()


def test_total_is_per_image_sum_with_recipe_gains():
    targets = torch.tensor([[0, 0, 8.0, 8.0, 40.0, 40.0]])
    maps = _maps(3, 2)
    base = v8_loss(2, box=1.0, cls=1.0, dfl=1.0)
    gained = v8_loss(2)
    total, raw = base(maps, targets)
    total_g, parts_g = gained(maps, targets)
    torch.testing.assert_close(parts_g, raw * torch.tensor([7.5, 0.5, 1.5]))
    torch.testing.assert_close(total_g, parts_g.sum() * 3)


def test_dual_loss_is_sum_of_one_to_many_and_one_to_one():
    targets = torch.tensor([[0, 1, 8.0, 12.0, 40.0, 52.0]])
    o2m, o2o = _maps(1, 2, seed=1), _maps(1, 2, seed=2)
    dual = DualAssignmentLoss(nc=2, stride=[8, 16, 32], **RECIPE)
    total, parts = dual({"one2many": o2m, "one2one": o2o}, targets)
    t_many, p_many = v8_loss(2, topk=10)(o2m, targets)
    t_one, p_one = v8_loss(2, topk=1)(o2o, targets)
    torch.testing.assert_close(total, t_many + t_one)
    torch.testing.assert_close(parts, p_many + p_one)


def test_build_loss_on_yolov8n_backpropagates():
    torch.manual_seed(0)
    model = build_model("yolov8n", nc=2).train()
    loss_fn = build_loss(model, load_defaults())
    assert isinstance(loss_fn, DetectionLoss) and loss_fn.topk == 10
    targets = torch.tensor([[0, 0, 10, 10, 60, 80], [1, 1, 50, 50, 150, 120.0]])
    total, parts = loss_fn(model(torch.rand(2, 3, 160, 160)), targets)
    total.backward()
    grads = [p.grad for p in model.parameters() if p.requires_grad]
    assert all(g is not None and torch.isfinite(g).all() for g in grads)
    assert float(parts.min()) > 0


def test_yolov10_trains_its_one_to_one_head_with_the_dual_loss():
    torch.manual_seed(0)
    model = build_model("yolov10n", nc=2).train()
    loss_fn = build_loss(model, load_defaults())
    assert isinstance(loss_fn, DualAssignmentLoss)
    assert loss_fn.one2many.topk == 10 and loss_fn.one2one.topk == 1
    targets = torch.tensor([[0, 0, 10, 10, 60, 80], [1, 1, 50, 50, 150, 120.0]])
    total, parts = loss_fn(model(torch.rand(2, 3, 160, 160)), targets)
    total.backward()
    head = model.head
    for branch in (head.one2one_cv2, head.one2one_cv3, head.cv2, head.cv3):
        grads = [p.grad for p in branch.parameters()]
        assert all(g is not None for g in grads) and sum(float(g.abs().sum()) for g in grads) > 0
