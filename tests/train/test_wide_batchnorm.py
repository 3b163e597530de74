"""The wide-view training BatchNorm equals PyTorch's: outputs, every gradient and the running statistics
within float rounding (the stated bound), with the module's own parameters, buffers and state_dict."""

import copy

import pytest
import torch
from torch import nn

from gnv2.models.ghostnetv2 import GhostBottleneckV2
from gnv2.train.wide_batchnorm import WideBatchNorm2d, describe_wide, use_wide_batchnorm, wide_eligible, widen_factor

# Stated bound: max |difference| / max |reference| per tensor. The sums run in another order (per copy,
# then combined), which moves FP32 results by a few 1e-6 relative on these maps; 5e-5 leaves room for
# other CPUs' reduction orders while a wrong formula (a missing term is O(1)) fails by orders of magnitude.
REL = 5e-5


def channels_last(t):
    return t.contiguous(memory_format=torch.channels_last)


def stock_and_wide(c, momentum=0.03):
    torch.manual_seed(c)
    stock = nn.BatchNorm2d(c, eps=1e-3, momentum=momentum)
    stock.weight.data.uniform_(0.5, 1.5)
    stock.bias.data.uniform_(-1.0, 1.0)
    stock.running_mean.uniform_(-0.2, 0.2)
    wide = copy.deepcopy(stock)
    assert use_wide_batchnorm(wide) == 1 and type(wide) is WideBatchNorm2d
    return stock, wide


def step(bn, x, dy, steps=2):
    """Two training steps (running statistics updated twice); outputs and gradients of the last."""
    for _ in range(steps):
        bn.zero_grad(set_to_none=True)
        xi = x.clone().requires_grad_(True)
        y = bn(xi)
        y.backward(dy)
    return {"y": y, "dx": xi.grad, "dw": bn.weight.grad, "db": bn.bias.grad, "running_mean": bn.running_mean,
            "running_var": bn.running_var}


def assert_close_rel(got, want, name, scale=0.0, bound=REL):
    """|got - want| <= REL * max(|want|, scale): ``scale`` for tensors whose exact value is ~0 (the bias of a
    BatchNorm that another BatchNorm follows gets only rounding noise as its gradient)."""
    err = float((got - want).detach().abs().max() / max(float(want.detach().abs().max()), scale))
    assert err <= bound, f"{name}: relative error {err:.2e} > {bound:.1e}"


@pytest.mark.parametrize("c, hw", [(8, (16, 32)), (12, (32, 16)), (24, (16, 32)), (36, (8, 64)), (60, (16, 32)),
                                   (92, (32, 16))])  # 4 images: 2048 pixels, MIN_PIXELS
@pytest.mark.parametrize("momentum", [0.03, None])
def test_wide_batchnorm_equals_stock(c, hw, momentum):
    stock, wide = stock_and_wide(c, momentum)
    x = channels_last(torch.randn(4, c, *hw) * 3 + 1.5)
    assert wide_eligible(wide, x) and widen_factor(c) > 1
    dy = channels_last(torch.randn_like(x))
    want, got = step(stock, x, dy), step(wide, x, dy)
    for key in want:
        assert_close_rel(got[key], want[key], key)
    assert got["y"].is_contiguous(memory_format=torch.channels_last)
    assert got["dx"].is_contiguous(memory_format=torch.channels_last)
    assert int(wide.num_batches_tracked) == int(stock.num_batches_tracked) == 2
    assert wide.state_dict().keys() == stock.state_dict().keys()


@pytest.mark.parametrize("c", [8, 36])
def test_wide_batchnorm_bf16_is_as_close_to_fp32_as_the_stock_kernel(c):
    """A BF16 map (what dense convs hand BatchNorm under autocast): the output and input gradient are BF16
    values within BF16 rounding of the FP32 result, as the stock kernel's; the statistics and parameter
    gradients stay FP32."""
    reference, wide = stock_and_wide(c)
    stock = copy.deepcopy(reference)
    x = channels_last(torch.randn(4, c, 16, 32) * 3 + 1.5).bfloat16()
    dy = channels_last(torch.randn(x.shape)).bfloat16()
    assert wide_eligible(wide, x)
    want = step(reference, x.float(), dy.float())
    got, base = step(wide, x, dy), step(stock, x, dy)
    assert got["y"].dtype == got["dx"].dtype == torch.bfloat16
    assert wide.running_var.dtype == wide.weight.grad.dtype == torch.float32
    for key in ("y", "dx"):  # BF16 spacing is 2^-8 relative; the stock kernel rounds once from FP32, the
        # wide input gradient twice (its statistics term, then the sum with a * dy): 2.8-3.6e-3 against 1.8-2.1e-3
        assert_close_rel(got[key].float(), want[key], key, bound=2 ** -7)
        assert_close_rel(base[key].float(), want[key], key, bound=2 ** -7)
    for key in ("dw", "db", "running_mean", "running_var"):
        assert_close_rel(got[key], want[key], key, bound=2 * REL)


def test_gradient_through_the_statistics_is_there():
    """Not just dy * w * invstd: the batch statistics' terms (k1 x + k0) are what make the rows sum to zero."""
    _, wide = stock_and_wide(24)
    x = channels_last(torch.randn(2, 24, 32, 32))
    assert wide_eligible(wide, x)
    got = step(wide, x, channels_last(torch.randn_like(x)), steps=1)
    # d/dx of a training BatchNorm is orthogonal to constants per channel: sum over (N, H, W) of dx is zero
    per_channel = got["dx"].sum((0, 2, 3)).abs().max()
    assert float(per_channel) < 1e-4 * float(got["dx"].abs().sum())


def test_other_maps_take_the_stock_kernel_bit_for_bit():
    stock, wide = stock_and_wide(24)
    big = (2, 24, 32, 32)  # 2048 pixels
    assert wide_eligible(wide, channels_last(torch.randn(big)))
    cases = [torch.randn(big),  # NCHW
             channels_last(torch.randn(2, 24, 32, 33)),  # width not divisible by the widening factor (2)
             channels_last(torch.randn(2, 24, 32, 30)),  # fewer than MIN_PIXELS pixels
             channels_last(torch.randn(big)).double()]  # neither FP32 nor BF16
    for x in cases:
        assert not wide_eligible(wide, x)
        if x.dtype == torch.float32:  # training mode, running statistics updated alike
            assert torch.equal(wide(x), stock(x)) and torch.equal(wide.running_var, stock.running_var)
    stock16, wide16 = stock_and_wide(32)
    x16 = channels_last(torch.randn(2, 32, 32, 32))
    assert widen_factor(32) == 1 and not wide_eligible(wide16, x16)  # already fills whole vectors
    wide.eval(), stock.eval()
    x = channels_last(torch.randn(big))
    assert not wide_eligible(wide, x)  # inference: the stock kernel
    assert torch.equal(wide(x), stock(x))
    wide.train(), stock.train()
    x = torch.randn(big, dtype=torch.float64)
    assert torch.equal(wide.double()(x), stock.double()(x))


def test_switch_keeps_parameters_state_dict_and_sync_batchnorm():
    block = GhostBottleneckV2(16, 36, 24, k=3, s=2, dfc=True)
    before = {k: v.clone() for k, v in block.state_dict().items()}
    params = [id(p) for p in block.parameters()]
    n = sum(type(m) is nn.BatchNorm2d for m in block.modules())
    assert use_wide_batchnorm(block) == n > 0
    assert [id(p) for p in block.parameters()] == params
    assert block.state_dict().keys() == before.keys()
    assert all(torch.equal(block.state_dict()[k], v) for k, v in before.items())
    sync = nn.Sequential(nn.SyncBatchNorm(8))
    assert use_wide_batchnorm(sync) == 0 and type(sync[0]) is nn.SyncBatchNorm
    assert "36" not in describe_wide(n, "cpu") and str(n) in describe_wide(n, "cpu")
    assert describe_wide(n, "cuda") == "batchnorm: stock kernels"


def test_ghost_bottleneck_trains_the_same():
    """A GhostNetV2 bottleneck (widths 36 and 18: both widened) forward and backward, stock against wide."""
    torch.manual_seed(0)
    stock = GhostBottleneckV2(16, 36, 24, k=3, s=2, dfc=True).train()
    wide = copy.deepcopy(stock)
    use_wide_batchnorm(wide)
    x = channels_last(torch.randn(2, 16, 64, 64))  # 2048 pixels after the stride 2: every map takes the wide view
    outs = []
    for m in (stock, wide):
        y = m(x)
        (y * y).sum().backward()
        outs.append((y, [p.grad for p in m.parameters()], [b for b in m.buffers()]))
    assert_close_rel(outs[1][0], outs[0][0], "output")
    scale = float(torch.stack([g.abs().max() for g in outs[0][1]]).median())  # the block's gradient scale
    for (name, _), g1, g0 in zip(stock.named_parameters(), outs[1][1], outs[0][1]):
        assert_close_rel(g1, g0, f"{name} gradient", scale)
    for b1, b0 in zip(outs[1][2], outs[0][2]):
        assert torch.equal(b1, b0) if not b0.is_floating_point() else torch.allclose(b1, b0, rtol=REL, atol=1e-6)
