"""Modules rewritten for a cheaper training step compute what their original formulation computed.

Each original formulation is kept here as a reference function over the same module (so the same
parameters); the rewritten module must match its outputs and every gradient (inputs and parameters)
within BOUND, and keep its state_dict keys and shapes, so every saved checkpoint still loads.
Channels-last input (what the trainer feeds on the CPU and on CUDA with ``channels_last: true``) must
give the same numbers as contiguous input.
"""

import pytest
import torch

from gnv2.models import build_model
from gnv2.models.attention import CBAM
from gnv2.models.ghostnetv2 import GhostConvV2
from gnv2.models.layers import cat_channels

BOUND = 1e-5  # relative (norm of the difference over the norm): float32 sums taken in another order
TOTAL_GRAD_REL = 1e-3  # all gradients of a whole detector together (as the Winograd kernels' bound)


def reference_cbam_forward(m, x):
    """CBAM as first written: the shared MLP run once per pooled map, x * channel recomputed for the output."""
    channel = (m.mlp(m.avg(x)) + m.mlp(x.amax(dim=(2, 3), keepdim=True))).sigmoid()
    y = x * channel
    pooled = torch.cat((y.mean(1, keepdim=True), y.amax(1, keepdim=True)), 1)
    return x * channel * m.spatial(pooled).sigmoid()


def rel(a, b):
    return float((a - b).detach().norm() / b.detach().norm().clamp(min=1e-12))


def outputs_and_grads(module, forward, x, seed=0):
    """Output, input gradient and parameter gradients of ``forward(module, x)`` under a fixed output gradient."""
    module.zero_grad(set_to_none=True)
    x = x.detach().clone().requires_grad_(True)
    y = forward(module, x)
    g = torch.randn(y.shape, generator=torch.Generator().manual_seed(seed))
    y.backward(g)
    grads = {n: p.grad.clone() for n, p in module.named_parameters()}
    return y.detach(), x.grad.clone(), grads


def assert_same_computation(module, reference, x):
    y, gx, gp = outputs_and_grads(module, lambda m, t: m(t), x)
    y_ref, gx_ref, gp_ref = outputs_and_grads(module, reference, x)
    assert rel(y, y_ref) <= BOUND and rel(gx, gx_ref) <= BOUND
    assert gp.keys() == gp_ref.keys() and len(gp) > 0
    for name in gp:
        assert rel(gp[name], gp_ref[name]) <= BOUND, name


@pytest.mark.parametrize("c, shape", [(64, (2, 12, 9)), (160, (3, 10, 10)), (512, (1, 5, 7))])
def test_cbam_matches_its_original_formulation_in_outputs_and_gradients(c, shape):
    torch.manual_seed(c)
    m = CBAM(c).train()
    b, h, w = shape
    x = torch.randn(b, c, h, w)
    assert_same_computation(m, reference_cbam_forward, x)
    assert_same_computation(m, reference_cbam_forward, x.contiguous(memory_format=torch.channels_last))
    channel, spatial = m.gates(x)
    assert rel(m(x), x * channel * spatial) <= BOUND


def test_cbam_state_dict_is_the_original_one():
    m = CBAM(160)
    assert {k: tuple(v.shape) for k, v in m.state_dict().items()} == {
        "mlp.0.weight": (10, 160, 1, 1), "mlp.2.weight": (160, 10, 1, 1), "spatial.weight": (1, 2, 7, 7)}


def test_gnv2_channels_last_input_trains_as_exactly_as_contiguous_input():
    """The whole detector: a channels-last batch gives the outputs and gradients of a contiguous one, both
    measured against the float64 computation (oneDNN's channels-last depthwise kernels sum in another order:
    ~2e-4 of the gradients' norm at 128 px, against ~4e-6 for contiguous input; Winograd's bound is 1e-3)."""
    torch.manual_seed(0)
    model = build_model("gnv2", nc=2).train()
    x = torch.rand(2, 3, 128, 128, generator=torch.Generator().manual_seed(1))
    state = {k: v.clone() for k, v in model.state_dict().items()}

    def run(inp, dtype=torch.float32):
        m = model.to(dtype)
        m.load_state_dict(state)  # BN statistics move on every training forward
        m.zero_grad(set_to_none=True)
        maps = m(inp.to(dtype))
        sum((t * torch.linspace(-1, 1, t.shape[1], dtype=dtype).view(1, -1, 1, 1)).sum() for t in maps).backward()
        grads = torch.cat([p.grad.flatten().double() for p in m.parameters() if p.grad is not None])
        return [t.detach().double() for t in maps], grads

    maps64, grads64 = run(x, torch.float64)
    maps, grads = run(x)
    maps_cl, grads_cl = run(x.contiguous(memory_format=torch.channels_last))
    assert all(t.is_contiguous(memory_format=torch.channels_last) for t in run_layout(model, x))  # it propagates
    assert all(rel(a, b) <= BOUND for a, b in zip(maps, maps64))
    assert all(rel(a, b) <= BOUND for a, b in zip(maps_cl, maps64))
    assert rel(grads, grads64) <= 1e-4 and rel(grads_cl, grads64) <= TOTAL_GRAD_REL


def reference_ghost_forward(m, x):
    """The Ghost module as first written: torch.cat of the primary and cheap halves."""
    y1 = m.primary(x)
    y = torch.cat((y1, m.cheap(y1)), 1)[:, : m.c2]
    return y if m.dfc is None else y * m.dfc(x, y.shape[-2:])


@pytest.mark.parametrize("c1, c2, dfc", [(16, 24, True), (24, 36, False), (12, 15, True)])
def test_ghost_module_with_dense_concat_gradients_is_the_original_bit_for_bit(c1, c2, dfc):
    torch.manual_seed(c2)
    m = GhostConvV2(c1, c2, dfc=dfc, dfc_down=1).train()
    for x in (torch.randn(2, c1, 10, 12), torch.randn(2, c1, 10, 12).contiguous(memory_format=torch.channels_last)):
        y, gx, gp = outputs_and_grads(m, lambda mod, t: mod(t), x)
        y_ref, gx_ref, gp_ref = outputs_and_grads(m, reference_ghost_forward, x)
        assert torch.equal(y, y_ref) and torch.equal(gx, gx_ref)  # the same sums: only copies differ
        assert gp.keys() == gp_ref.keys() and all(torch.equal(gp[k], gp_ref[k]) for k in gp)


@pytest.mark.parametrize("layout", [torch.channels_last, torch.contiguous_format])
def test_cat_channels_hands_each_input_a_dense_gradient_in_the_output_layout(layout):
    a = torch.randn(2, 8, 5, 6).contiguous(memory_format=layout).requires_grad_(True)
    b = torch.randn(2, 3, 5, 6).contiguous(memory_format=layout).requires_grad_(True)
    seen = []
    a.register_hook(seen.append), b.register_hook(seen.append)
    y = cat_channels((a, b), training=True)
    assert torch.equal(y, torch.cat((a, b), 1))
    g = torch.randn(2, 11, 5, 6).contiguous(memory_format=layout)
    y.backward(g)
    assert torch.equal(a.grad, g[:, :8]) and torch.equal(b.grad, g[:, 8:])
    assert len(seen) == 2 and all(t.is_contiguous(memory_format=layout) for t in seen)
    with torch.no_grad():  # evaluation and export: torch.cat itself
        assert torch.equal(cat_channels((a, b), training=True), torch.cat((a, b), 1))
    assert type(cat_channels((a, b), training=False).grad_fn).__name__ == type(torch.cat((a, b), 1).grad_fn).__name__


def run_layout(model, x):
    with torch.no_grad():
        return model.float()(x.contiguous(memory_format=torch.channels_last))
