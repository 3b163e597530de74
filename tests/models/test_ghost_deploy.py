"""GhostNetV2's deploy form: fused bottlenecks without a DFC gate or SE send ghost1's halves to the next convs apart.

The fused model must compute what the fused model without that path computes (float rounding: the 1x1 conv's
sum is split in two), keep its parameter count (the weights are sliced, not copied twice), leave DFC and SE
blocks as they were, and export to an ONNX graph with fewer channel concats.
"""

import onnx
import pytest
import torch
from torch import nn

from gnv2.models import build_model
from gnv2.models import ghostnetv2 as ghost
from gnv2.models.ghostnetv2 import GhostBottleneckV2, HalvesToProjection
from gnv2.runtime.backends import deploy_copy


def fused(model, split):
    if split:
        return deploy_copy(model)
    keep = ghost._splittable
    ghost._splittable = lambda block: False
    try:
        return deploy_copy(model)
    finally:
        ghost._splittable = keep


def randomise_norms(model, seed=0):
    """BatchNorm statistics and affines away from their identity init, so the fused weights are not trivial."""
    gen = torch.Generator().manual_seed(seed)
    for m in model.modules():
        if isinstance(m, nn.BatchNorm2d):
            for t in (m.weight, m.bias, m.running_mean):
                t.data.copy_(torch.randn(t.shape, generator=gen) * 0.5)
            m.running_var.data.copy_(torch.rand(m.running_var.shape, generator=gen) + 0.5)
    return model


@pytest.mark.parametrize("stride", [1, 2])
def test_a_split_bottleneck_equals_the_fused_one(stride):
    torch.manual_seed(stride)
    block = randomise_norms(GhostBottleneckV2(16, 48 if stride == 2 else 16, 24 if stride == 2 else 16, 3, stride,
                                              dfc=False)).eval()
    x = torch.randn(2, 16, 20, 18)
    plain, split = fused(block, False), fused(block, True)
    assert plain.halves is None and isinstance(split.halves, HalvesToProjection)
    assert (split.halves.dw_a is not None) == (stride == 2)
    with torch.no_grad():
        want, got = plain(x), split(x)
    assert got.shape == want.shape
    assert float((got - want).abs().max()) <= 1e-5 * float(want.abs().max())
    assert sum(p.numel() for p in split.parameters()) == sum(p.numel() for p in plain.parameters())


def test_an_odd_width_keeps_its_slice():
    torch.manual_seed(0)
    block = randomise_norms(GhostBottleneckV2(12, 22, 12, 3, 2, dfc=False)).eval()  # ghost1: 11 + 11 halves
    x = torch.randn(1, 12, 16, 16)
    with torch.no_grad():
        want, got = fused(block, False)(x), fused(block, True)(x)
    assert float((got - want).abs().max()) <= 1e-5 * float(want.abs().max())


def test_gnv2_splits_only_its_dfc_free_blocks_and_keeps_its_output():
    torch.manual_seed(0)
    model = randomise_norms(build_model("gnv2", nc=2)).eval()
    split = fused(model, True)
    blocks = [m for m in split.modules() if isinstance(m, GhostBottleneckV2)]
    assert [b.halves is not None for b in blocks[:3]] == [True, True, False]  # blocks 0-1 have no DFC gate
    assert all(b.halves is None for b in blocks if b.ghost1.dfc is not None or not isinstance(b.se, nn.Identity))
    x = torch.rand(1, 3, 96, 96)
    with torch.no_grad():
        want, got = fused(model, False)(x), split(x)
    assert float((got - want).abs().max()) <= 1e-4 * float(want.abs().max())
    assert not any(isinstance(m, HalvesToProjection) for m in model.modules())  # the caller's model is untouched


def test_the_exported_graph_has_two_concats_fewer(tmp_path):
    model = build_model("gnv2", nc=2).eval()
    counts = []
    for split in (False, True):
        path = tmp_path / f"gnv2_{split}.onnx"
        torch.onnx.export(fused(model, split), torch.rand(1, 3, 64, 64), str(path), dynamo=False, opset_version=17)
        counts.append(sum(n.op_type == "Concat" for n in onnx.load(str(path)).graph.node))
    assert counts[1] == counts[0] - 2
