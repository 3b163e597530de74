"""Fast training kernels (Winograd 3x3, row depthwise): same maths as the direct conv (to rounding), same
parameters and state_dict, deterministic, and never used outside training."""

import pytest
import torch
from torch import nn

from gnv2.models import build_model
from gnv2.train.train_kernels import (RowDepthwiseConv2d, WinogradConv2d, use_direct_kernels, use_train_kernels,
                                      winograd_available, winograd_eligible)

needs_nnpack = pytest.mark.skipif(not winograd_available(), reason="this torch build has no NNPACK")


def _grads(conv, x, g):
    x = x.clone().requires_grad_()
    conv.zero_grad(set_to_none=True)
    y = conv(x)
    y.backward(g)
    return y.detach(), x.grad, conv.weight.grad.clone()


def _check_against_direct(conv, kernel_class, shape, tolerance):
    c_out = conv.out_channels
    x, g = torch.randn(shape), torch.randn(shape[0], c_out, *shape[2:])
    ref = _grads(conv, x, g)
    counts = use_train_kernels(conv)
    assert sum(counts.values()) == 1 and type(conv) is kernel_class
    got = _grads(conv, x, g)
    for a, b in zip(got, ref):
        assert a.shape == b.shape
        assert (a - b).abs().max() <= tolerance * b.abs().max()  # rounding, not a different result
    return got, ref


@needs_nnpack
@pytest.mark.parametrize("shape,c_out", [((4, 16, 12, 12), 24), ((2, 32, 17, 9), 8), ((1, 8, 5, 7), 16)])
def test_winograd_forward_and_both_gradients_match_the_direct_conv(shape, c_out):
    torch.manual_seed(0)
    got, ref = _check_against_direct(nn.Conv2d(shape[1], c_out, 3, 1, 1, bias=False), WinogradConv2d, shape, 2e-4)
    assert not torch.equal(got[0], ref[0])  # the Winograd kernel really ran


@pytest.mark.parametrize("shape,k", [((2, 12, 9, 14), 5), ((1, 8, 6, 6), 3), ((3, 4, 11, 7), 7)])
def test_row_depthwise_gradients_match_the_direct_conv(shape, k):
    torch.manual_seed(0)
    conv = nn.Conv2d(shape[1], shape[1], (1, k), 1, (0, k // 2), groups=shape[1], bias=False)
    _check_against_direct(conv, RowDepthwiseConv2d, shape, 1e-5)


@needs_nnpack
def test_switch_keeps_parameters_and_only_takes_eligible_convs():
    torch.manual_seed(0)
    model = build_model("gnv2", nc=2).train()
    params = [id(p) for p in model.parameters()]
    keys = list(model.state_dict())
    convs = [m for m in model.modules() if type(m) is nn.Conv2d]
    dense3 = sum(m.kernel_size == (3, 3) and m.stride == (1, 1) and m.groups == 1 for m in convs)
    rows = sum(m.kernel_size[0] == 1 and m.kernel_size[1] > 1 and m.groups == m.in_channels for m in convs)
    assert use_train_kernels(model) == {"winograd": dense3, "row_depthwise": rows} and dense3 > 0 and rows > 0
    assert [id(p) for p in model.parameters()] == params and list(model.state_dict()) == keys
    assert all(winograd_eligible(m) for m in model.modules() if type(m) is WinogradConv2d)
    assert use_direct_kernels(model) == dense3 + rows
    assert all(type(m) is nn.Conv2d for m in model.modules() if isinstance(m, nn.Conv2d))


def test_eval_and_no_grad_run_the_direct_kernel_exactly():
    torch.manual_seed(0)
    model = build_model("gnv2", nc=2)
    x = torch.rand(1, 3, 64, 64)
    reference = model.eval()(x)[0]
    use_train_kernels(model)
    assert torch.equal(model.eval()(x)[0], reference)
    model.train()
    with torch.no_grad():
        a = model(x)
    use_direct_kernels(model)
    with torch.no_grad():
        b = model(x)
    assert all(torch.equal(p, q) for p, q in zip(a, b))


def test_training_step_is_deterministic():
    torch.manual_seed(0)
    model = build_model("gnv2", nc=2).train()
    use_train_kernels(model)
    x = torch.rand(2, 3, 64, 64)

    def step():
        model.zero_grad(set_to_none=True)
        sum(p.square().mean() for p in model(x)).backward()
        return [p.grad.clone() for p in model.parameters() if p.requires_grad]

    assert all(torch.equal(a, b) for a, b in zip(step(), step()))


def test_a_shape_nnpack_refuses_falls_back_to_the_direct_conv(monkeypatch):
    torch.manual_seed(0)
    conv = nn.Conv2d(4, 6, 3, 1, 1, bias=False)
    x, g = torch.randn(2, 4, 7, 7), torch.randn(2, 6, 7, 7)
    ref = _grads(conv, x, g)

    def refuse(*args):
        raise RuntimeError("NNPACK SpatialConvolution_updateOutput failed")

    monkeypatch.setattr(torch, "_nnpack_spatial_convolution", refuse)
    conv.__class__ = WinogradConv2d
    assert all(torch.equal(a, b) for a, b in zip(_grads(conv, x, g), ref))


@needs_nnpack
def test_an_input_gradient_nnpack_refuses_falls_back_to_the_direct_one(monkeypatch):
    torch.manual_seed(0)
    conv = nn.Conv2d(4, 6, 3, 1, 1, bias=False)
    x, g = torch.randn(2, 4, 7, 7), torch.randn(2, 6, 7, 7)
    ref = _grads(conv, x, g)
    real, calls = torch._nnpack_spatial_convolution, []

    def forward_only(*args):
        calls.append(args[0].shape)
        if len(calls) > 1:
            raise RuntimeError("NNPACK SpatialConvolution_updateOutput failed")
        return real(*args)

    monkeypatch.setattr(torch, "_nnpack_spatial_convolution", forward_only)
    conv.__class__ = WinogradConv2d
    got = _grads(conv, x, g)
    assert len(calls) == 2  # forward through NNPACK, the input gradient refused
    assert torch.equal(got[1], ref[1]) and torch.equal(got[2], ref[2])  # both gradients from oneDNN
