"""The global pool's channels-last gradient: the stock module's values bit for bit, in the map's layout."""

import copy

import pytest
import torch
from torch import nn

from gnv2.models.layers import SqueezeExcite
from gnv2.train.global_pool import GlobalAvgPoolCL, use_channels_last_pool_grads
from gnv2.train.kernel_choice import use_layout_views

CL = torch.channels_last


def grads(module, x, dtype=torch.float32):
    module.zero_grad(set_to_none=True)
    xi = x.clone().requires_grad_(True)
    with torch.autocast("cpu", torch.bfloat16, enabled=dtype == torch.bfloat16):
        y = module(xi)
    y.backward(torch.linspace(-1, 1, y.numel()).view(y.shape).to(y.dtype))
    return y, xi.grad, [p.grad for p in module.parameters()]


@pytest.mark.parametrize("dtype", [torch.float32, torch.bfloat16])
def test_squeeze_excite_equals_the_stock_pool_bit_for_bit_with_a_channels_last_gradient(dtype):
    torch.manual_seed(0)
    stock = SqueezeExcite(24, 8).train()
    swapped = copy.deepcopy(stock)
    assert use_channels_last_pool_grads(swapped) == 1 and type(swapped.pool) is GlobalAvgPoolCL
    x = torch.randn(2, 24, 12, 10).contiguous(memory_format=CL)
    want, got = grads(stock, x, dtype), grads(swapped, x, dtype)
    assert torch.equal(got[0], want[0]) and torch.equal(got[1], want[1])
    assert all(torch.equal(a, b) for a, b in zip(got[2], want[2]))
    assert got[1].is_contiguous(memory_format=CL)
    assert swapped.state_dict().keys() == stock.state_dict().keys()


def test_pool_alone_hands_back_the_mean_gradient_in_channels_last():
    pool = nn.AdaptiveAvgPool2d(1)
    use_channels_last_pool_grads(pool)
    x = torch.randn(3, 5, 4, 6).contiguous(memory_format=CL).requires_grad_(True)
    g = torch.randn(3, 5, 1, 1)
    pool(x).backward(g)
    assert x.grad.is_contiguous(memory_format=CL) and not x.grad.is_contiguous()
    assert torch.equal(x.grad, (g / 24).expand(3, 5, 4, 6).contiguous())


def test_only_global_pools_switch_and_other_maps_take_the_stock_module():
    model = nn.Sequential(nn.AdaptiveAvgPool2d(1), nn.AdaptiveAvgPool2d((1, 1)), nn.AdaptiveAvgPool2d(2))
    assert use_channels_last_pool_grads(model) == 2 and type(model[2]) is nn.AdaptiveAvgPool2d
    pool = model[0]
    nchw = torch.randn(2, 4, 5, 5, requires_grad=True)
    pool(nchw).sum().backward()
    assert nchw.grad.is_contiguous()  # the stock backward: NCHW in, NCHW out
    pool.eval()
    x = torch.randn(2, 4, 5, 5).contiguous(memory_format=CL).requires_grad_(True)
    assert "GlobalMean" not in pool(x).grad_fn.name()  # evaluation runs the stock module


def test_every_training_run_takes_it():
    model = nn.Sequential(nn.Conv2d(3, 8, 3), nn.AdaptiveAvgPool2d(1))
    use_layout_views(model)
    assert type(model[1]) is GlobalAvgPoolCL
