"""Winograd training convs: same maths as the direct conv (to Winograd rounding), same parameters and
state_dict, deterministic, and never used outside training."""

import pytest
import torch
from torch import nn

from gnv2.models import build_model
from gnv2.models.winograd import WinogradConv2d, use_winograd, winograd_available, winograd_eligible

pytestmark = pytest.mark.skipif(not winograd_available(), reason="this torch build has no NNPACK")


def _grads(conv, x, g):
    x = x.clone().requires_grad_()
    conv.zero_grad(set_to_none=True)
    y = conv(x)
    y.backward(g)
    return y.detach(), x.grad, conv.weight.grad.clone()


@pytest.mark.parametrize("shape,c_out", [((4, 16, 12, 12), 24), ((2, 32, 17, 9), 8), ((1, 8, 5, 7), 16)])
def test_forward_and_both_gradients_match_the_direct_conv(shape, c_out):
    torch.manual_seed(0)
    direct = nn.Conv2d(shape[1], c_out, 3, 1, 1, bias=False)
    x, g = torch.randn(shape), torch.randn(shape[0], c_out, *shape[2:])
    ref = _grads(direct, x, g)
    assert use_winograd(direct) == 1 and type(direct) is WinogradConv2d
    got = _grads(direct, x, g)
    for a, b in zip(got, ref):
        assert a.shape == b.shape
        assert (a - b).abs().max() <= 2e-4 * b.abs().max()  # Winograd rounding, not a different result
    assert not torch.equal(got[0], ref[0])  # the Winograd kernel really ran


def test_switch_keeps_parameters_and_only_takes_3x3_stride1_convs():
    torch.manual_seed(0)
    model = build_model("yolov8n", nc=2).train()
    params = [id(p) for p in model.parameters()]
    keys = list(model.state_dict())
    expected = sum(type(m) is nn.Conv2d and m.kernel_size == (3, 3) and m.stride == (1, 1) for m in model.modules())
    assert use_winograd(model) == expected > 0
    assert [id(p) for p in model.parameters()] == params and list(model.state_dict()) == keys
    assert all(winograd_eligible(m) for m in model.modules() if type(m) is WinogradConv2d)
    assert not any(type(m) is WinogradConv2d and m.stride != (1, 1) for m in model.modules())
    assert use_winograd(model, enabled=False) == expected
    assert not any(type(m) is WinogradConv2d for m in model.modules())


def test_eval_and_no_grad_run_the_direct_kernel_exactly():
    torch.manual_seed(0)
    model = build_model("yolov8n", nc=2)
    x = torch.rand(1, 3, 64, 64)
    reference = model.eval()(x)[0]
    use_winograd(model)
    assert torch.equal(model.eval()(x)[0], reference)
    model.train()
    with torch.no_grad():
        a = model(x)
    use_winograd(model, enabled=False)
    with torch.no_grad():
        b = model(x)
    assert all(torch.equal(p, q) for p, q in zip(a, b))


def test_training_step_is_deterministic():
    torch.manual_seed(0)
    model = build_model("yolov8n", nc=2).train()
    use_winograd(model)
    x = torch.rand(2, 3, 64, 64)

    def step():
        model.zero_grad(set_to_none=True)
        sum(p.square().mean() for p in model(x)).backward()
        return [p.grad.clone() for p in model.parameters() if p.requires_grad]

    assert all(torch.equal(a, b) for a, b in zip(step(), step()))
