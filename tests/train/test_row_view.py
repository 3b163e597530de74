"""1 x k depthwise convs run as k x 1 convs of the rows' view equal the stock conv: outputs and input
gradients within float rounding, weight gradients within the stated bound, same parameters and state_dict."""

import copy

import pytest
import torch
from torch import nn

from gnv2.models import build_model
from gnv2.models.ghostnetv2 import DFCAttention
from gnv2.train.row_view import RowViewConv2d, describe_row_view, row_view_eligible, rows_view, use_row_view
from gnv2.train.train_kernels import RowDepthwiseConv2d, use_direct_kernels, use_train_kernels

# Stated bounds: max |difference| / max |reference| per tensor. The view runs the same products through the
# library's k x 1 kernels, so outputs and input gradients differ by rounding at most (bit-identical on the
# CPUs measured); the weight gradient sums N*H*W products in another order, a few 1e-6 relative in FP32 on
# these maps. A wrong tap order or a shifted pad (an O(1) change) fails by orders of magnitude.
REL = 5e-5
# BF16 results round at least once (2^-8 relative); CPUs without native BF16 emulate it with partial sums that
# round as well (the weight gradient of this test's map: 1.3e-2 through the view, 4.5e-3 through the stock
# kernel with oneDNN limited to AVX2; both 1.8e-3 on an AVX-512-BF16 CPU). 2^-5 is a few such roundings.
BF16_REL = 2.0 ** -5


def channels_last(t):
    return t.contiguous(memory_format=torch.channels_last)


def assert_close_rel(got, want, name, bound=REL):
    err = float((got.detach().float() - want.detach().float()).abs().max() / want.detach().float().abs().max())
    assert err <= bound, f"{name}: relative error {err:.2e} > {bound:.1e}"


def stock_and_view(c, k, pad):
    torch.manual_seed(c * 10 + k)
    stock = nn.Conv2d(c, c, (1, k), 1, (0, pad), groups=c, bias=False)
    view = copy.deepcopy(stock)
    assert use_row_view(view) == 1 and type(view) is RowViewConv2d
    return stock, view


def run(conv, x, dy, dtype=torch.float32):
    conv.zero_grad(set_to_none=True)
    xi = x.clone().requires_grad_(True)
    with torch.autocast("cpu", torch.bfloat16, enabled=dtype == torch.bfloat16):
        y = conv(xi)
    y.backward(dy.to(y.dtype))
    return {"y": y, "dx": xi.grad, "dw": conv.weight.grad}


@pytest.mark.parametrize("c, k, pad, hw", [(8, 5, 2, (6, 20)), (36, 5, 2, (10, 16)), (72, 3, 1, (7, 9)),
                                           (24, 7, 3, (5, 12)), (12, 5, 0, (8, 11))])
def test_row_view_equals_the_stock_conv(c, k, pad, hw):
    stock, view = stock_and_view(c, k, pad)
    x = channels_last(torch.randn(3, c, *hw))
    dy = channels_last(torch.randn(3, c, hw[0], hw[1] - k + 1 + 2 * pad))
    want, got = run(stock, x, dy), run(view, x, dy)
    assert got["y"].shape == want["y"].shape and got["y"].is_contiguous(memory_format=torch.channels_last)
    assert got["dx"].is_contiguous(memory_format=torch.channels_last)
    assert torch.equal(got["y"], want["y"]) and torch.equal(got["dx"], want["dx"])  # the 1 x k kernels' own
    assert_close_rel(got["dw"], want["dw"], "dw")  # through the view: the same sums in another order


def test_row_view_under_bf16_autocast_is_as_close_to_the_exact_result_as_bf16_allows():
    """Both the stock conv and the view, from the same BF16 operands, against the float64 result."""
    stock, view = stock_and_view(72, 5, 2)
    x = channels_last(torch.randn(4, 72, 12, 20)).bfloat16()
    dy = channels_last(torch.randn(4, 72, 12, 20))
    exact = copy.deepcopy(stock).double()
    exact.weight.data = stock.weight.detach().bfloat16().double()  # what autocast hands the kernel
    want = run(exact, x.double(), dy.bfloat16().double(), torch.float64)
    for conv in (stock, view):
        got = run(conv, x, dy, torch.bfloat16)
        assert got["y"].dtype == torch.bfloat16
        for name in want:
            assert_close_rel(got[name], want[name], f"{type(conv).__name__} {name}", BF16_REL)


def test_view_is_the_same_memory_and_the_kernel_the_transposed_one():
    """The rows' view is no copy, and the conv it runs is the transposed kernel down each row (float64)."""
    x = channels_last(torch.randn(2, 4, 3, 8, dtype=torch.float64))
    w = torch.randn(4, 1, 1, 3, dtype=torch.float64)
    rows = rows_view(x)
    assert rows.shape == (6, 4, 8, 1) and rows.data_ptr() == x.data_ptr()
    assert rows.is_contiguous(memory_format=torch.channels_last)
    y = torch.nn.functional.conv2d(rows, w.transpose(2, 3), None, 1, (1, 0), 1, 4)  # the column conv of the view
    y = y.permute(0, 2, 3, 1).reshape(2, 3, 8, 4).permute(0, 3, 1, 2)
    pad = torch.nn.functional.pad(x, (1, 1))
    want = sum(pad[..., j:j + 8] * w[:, :, 0, j].view(1, 4, 1, 1) for j in range(3))
    assert torch.allclose(y, want, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("case", ["nchw", "eval", "no_grad"])
def test_other_maps_take_the_stock_conv_bit_for_bit(case):
    stock, view = stock_and_view(36, 5, 2)
    x = torch.randn(2, 36, 6, 10)
    if case != "nchw":
        x = channels_last(x)
    if case == "eval":
        stock.eval(), view.eval()
    with torch.set_grad_enabled(case != "no_grad"):
        assert torch.equal(view(x), stock(x))


def test_only_row_depthwise_convs_are_switched_and_the_state_dict_is_unchanged():
    convs = {"row": nn.Conv2d(8, 8, (1, 5), 1, (0, 2), groups=8, bias=False),
             "column": nn.Conv2d(8, 8, (5, 1), 1, (2, 0), groups=8, bias=False),
             "dense_row": nn.Conv2d(8, 8, (1, 5), 1, (0, 2), bias=False),
             "strided": nn.Conv2d(8, 8, (1, 5), 2, (0, 2), groups=8, bias=False),
             "biased": nn.Conv2d(8, 8, (1, 5), 1, (0, 2), groups=8),
             "h_padded": nn.Conv2d(8, 8, (1, 5), 1, (1, 2), groups=8, bias=False)}
    assert [n for n, c in convs.items() if row_view_eligible(c)] == ["row"]
    model = nn.ModuleDict(convs)
    before = {k: v.clone() for k, v in model.state_dict().items()}
    assert use_row_view(model) == 1 and type(model["row"]) is RowViewConv2d
    assert all(type(c) is nn.Conv2d for n, c in model.items() if n != "row")
    after = model.state_dict()
    assert list(after) == list(before) and all(torch.equal(after[k], before[k]) for k in before)
    assert use_direct_kernels(model) == 1 and type(model["row"]) is nn.Conv2d


def test_gnv2_dfc_gate_and_its_gradients_match_with_the_view():
    """Every DFC attention of GNV2 switches, and a gate's output and every parameter gradient match."""
    model = build_model("gnv2", nc=2)
    dfcs = [m for m in model.modules() if isinstance(m, DFCAttention)]
    assert use_row_view(copy.deepcopy(model)) == len(dfcs) > 0
    torch.manual_seed(0)
    stock = DFCAttention(24, 48, 1, 1, down=1).train()
    view = copy.deepcopy(stock)
    assert use_row_view(view) == 1
    x = channels_last(torch.randn(2, 24, 16, 20))
    outs = []
    for m in (stock, view):
        xi = x.clone().requires_grad_(True)
        gate = m(xi, x.shape[-2:])
        gate.backward(torch.linspace(-1, 1, gate.numel()).view_as(gate))
        outs.append((gate, xi.grad, {n: p.grad for n, p in m.named_parameters()}))
    assert_close_rel(outs[1][0], outs[0][0], "gate")
    assert_close_rel(outs[1][1], outs[0][1], "dx")
    for name, grad in outs[0][2].items():
        assert_close_rel(outs[1][2][name], grad, name)


def test_the_named_row_depthwise_set_takes_the_view_on_channels_last_maps():
    stock, _ = stock_and_view(36, 5, 2)
    named = copy.deepcopy(stock)
    assert use_train_kernels(named, winograd=False) == {"winograd": 0, "row_depthwise": 1}
    assert type(named) is RowDepthwiseConv2d and use_row_view(named) == 1  # counted, class kept
    for x in (channels_last(torch.randn(2, 36, 6, 10)), torch.randn(2, 36, 6, 10)):  # the view; transposed copies
        dy = torch.randn(2, 36, 6, 10)
        want, got = run(stock, x, dy), run(named, x, dy)
        for name in want:
            assert_close_rel(got[name], want[name], name)


def test_describe_names_the_count_and_where_it_applies():
    assert describe_row_view(10, "cpu") == ("row depthwise convs: 1xk as kx1 of the rows' view on channels-last "
                                            "CPU maps (10 convs)")
    assert describe_row_view(0, "cpu") == describe_row_view(10, "cuda") == "row depthwise convs: stock kernels"
