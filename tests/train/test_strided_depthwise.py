"""3x3 stride-2 depthwise convs under BF16: the stock conv's forward, gradients through a stride-1 conv."""

import copy

import pytest
import torch
import torch.nn.functional as F
from torch import nn

from gnv2.train import amp
from gnv2.train.strided_depthwise import StridedDepthwiseBF16, bf16_strided_depthwise, upsampled_input_grad

CL = torch.channels_last


@pytest.mark.parametrize("shape", [(2, 8, 12, 10), (3, 20, 9, 7), (1, 48, 16, 16)])
def test_the_upsampled_route_is_the_strided_input_gradient(shape):
    torch.manual_seed(shape[1])
    x = torch.randn(shape).contiguous(memory_format=CL)
    w = torch.randn(shape[1], 1, 3, 3)
    dy = torch.randn_like(F.conv2d(x, w, None, 2, 1, 1, shape[1]))
    want = torch.ops.aten.convolution_backward(dy, x, w, None, [2, 2], [1, 1], [1, 1], False, [0, 0], shape[1],
                                               [True, False, False])[0]
    got = upsampled_input_grad(dy, w, x.shape)
    assert got.shape == want.shape and got.is_contiguous(memory_format=CL)
    # each pixel sums the same 1-4 products (plus zeros) in another order: float rounding (<= 2e-6 measured)
    assert float((got - want).abs().max()) <= 1e-6 * float(want.abs().max())


def test_under_bf16_autocast_it_computes_in_bf16_within_bf16_rounding_of_the_exact_gradients():
    torch.manual_seed(0)
    stock = nn.Conv2d(24, 24, 3, 2, 1, groups=24, bias=False)
    conv = copy.deepcopy(stock)
    assert bf16_strided_depthwise(conv)
    conv.__class__ = StridedDepthwiseBF16
    x = torch.randn(4, 24, 20, 16).contiguous(memory_format=CL).bfloat16().requires_grad_(True)
    with torch.autocast("cpu", torch.bfloat16):
        y = conv(x)
    assert y.dtype == torch.bfloat16 and torch.equal(y, F.conv2d(x.detach(), stock.weight.bfloat16(), None, 2, 1, 1, 24))
    dy = torch.randn_like(y)
    y.backward(dy)
    x64 = x.detach().double().requires_grad_(True)
    w64 = stock.weight.detach().bfloat16().double().requires_grad_(True)  # the BF16 operands, exactly
    F.conv2d(x64, w64, None, 2, 1, 1, 24).backward(dy.double())
    for got, want in ((x.grad, x64.grad), (conv.weight.grad, w64.grad)):
        assert got.dtype in (torch.bfloat16, torch.float32)
        assert float((got.double() - want).abs().max()) <= 2 ** -7 * float(want.abs().max())
    assert x.grad.is_contiguous(memory_format=CL)


def test_gnv2_takes_it_for_its_3x3_strided_depthwise_convs_only_and_nchw_maps_keep_the_fp32_island():
    from gnv2.models import build_model

    model = build_model("gnv2", nc=2).train()
    keys = {k: v.clone() for k, v in model.state_dict().items()}
    amp.grouped_convs_in_fp32(model, "bf16")
    swapped = [m for m in model.modules() if type(m) is StridedDepthwiseBF16]
    island = [m for m in model.modules() if type(m) is amp.GroupedConvFP32]
    assert swapped and island and all(m.kernel_size == (3, 3) for m in swapped)
    assert all(m.kernel_size != (3, 3) or m.stride != (2, 2) for m in island)
    assert all(torch.equal(model.state_dict()[k], v) for k, v in keys.items())
    conv = swapped[0]
    nchw = torch.randn(2, conv.in_channels, 12, 12)
    with torch.autocast("cpu", torch.bfloat16):
        assert conv(nchw).dtype == torch.float32  # the FP32 island, as before
    with torch.no_grad():  # outside autocast: the stock conv
        assert torch.equal(conv(nchw), F.conv2d(nchw, conv.weight, None, 2, 1, 1, conv.groups))
