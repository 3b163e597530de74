"""Attention, downsampling and YOLOv10 modules: shapes, and one property from each module's paper."""

import copy

import pytest
import torch
from torch import nn

from gnv2.models.attention import CBAM, ECA, MHSA, EffectiveSE, eca_kernel_size, relative_index
from gnv2.models.conv import Conv
from gnv2.models.downsample import ADown, RFCAConv, SCDown
from gnv2.models.yolov10 import CIB, PSA, Attention, C2fCIB, RepVGGDW, v10Detect
from zoo_testing import fused_matches, n_params, one_torch_thread, randomize_bn  # noqa: F401


# --- attention ---------------------------------------------------------------------------------------------

def test_cbam_output_is_input_times_gates_in_unit_interval():
    torch.manual_seed(0)
    m = CBAM(64).eval()
    x = torch.randn(2, 64, 12, 9)
    channel, spatial = m.gates(x)
    assert channel.shape == (2, 64, 1, 1) and spatial.shape == (2, 1, 12, 9)
    for gate in (channel, spatial):
        assert gate.min() > 0 and gate.max() < 1
    assert torch.allclose(m(x), x * channel * spatial)
    assert m.mlp[0].out_channels == 64 // 16  # reduction 16
    assert m.spatial.kernel_size == (7, 7) and m.spatial.in_channels == 2  # mean and max over channels


@pytest.mark.parametrize("c,k", [(16, 3), (64, 3), (128, 5), (256, 5), (512, 5), (2048, 7)])
def test_eca_kernel_size_follows_channel_count(c, k):
    # ECA-Net: k = |log2(C)/gamma + b/gamma| rounded to odd, gamma=2, b=1
    assert eca_kernel_size(c) == k
    m = ECA(c)
    assert m.k == k and m.conv.weight.numel() == k  # one k-tap filter shared by all channels, no reduction


def test_eca_gates_channels_only():
    torch.manual_seed(0)
    m = ECA(32)
    x = torch.randn(2, 32, 5, 7)
    gate = m.gate(x)
    assert gate.shape == (2, 32, 1, 1) and gate.min() > 0 and gate.max() < 1
    assert torch.allclose(m(x), x * gate)


def test_effective_se_is_one_full_width_conv_with_hard_sigmoid():
    m = EffectiveSE(48)
    assert n_params(m) == 48 * 48 + 48
    x = torch.randn(1, 48, 6, 6) * 10
    y = m(x)
    ratio = y / x
    assert y.shape == x.shape
    assert ratio.min() >= -1e-6 and ratio.max() <= 1 + 1e-6  # hard-sigmoid gate in [0, 1]


def test_relative_index_is_clipped_offset():
    idx = relative_index(6, 2, "cpu")
    assert idx[0].tolist() == [2, 3, 4, 4, 4, 4]
    assert idx[5].tolist() == [0, 0, 0, 0, 1, 2]


@pytest.mark.parametrize("h,w", [(6, 10), (3, 40), (20, 20)])
def test_mhsa_works_at_any_size(h, w):
    torch.manual_seed(0)
    m = MHSA(32, heads=4, max_dist=8)
    x = torch.randn(2, 32, h, w, requires_grad=True)
    y = m(x)
    assert y.shape == x.shape
    y.square().mean().backward()
    assert m.rel_h.grad.abs().sum() > 0 and m.rel_w.grad.abs().sum() > 0


def test_mhsa_position_logits_depend_only_on_relative_offset():
    """BoTNet's relative encoding: with the same query everywhere, logit(p, p') is a function of p' - p."""
    torch.manual_seed(0)
    m = MHSA(16, heads=2, max_dist=3)
    h, w = 4, 7
    q = torch.randn(1, 2, 1, 1, 8).expand(1, 2, h, w, 8)
    logits = m.position_logits(q, h, w).view(2, h, w, h, w)
    # query (1, 1) -> key (2, 3) and query (2, 2) -> key (3, 4): same offset (1, 2)
    assert torch.allclose(logits[:, 1, 1, 2, 3], logits[:, 2, 2, 3, 4])
    # offsets beyond max_dist are clipped: dx = 4 and dx = 6 read the same table row
    assert torch.allclose(logits[:, 0, 0, 0, 4], logits[:, 0, 0, 0, 6])
    assert not torch.allclose(logits[:, 0, 0, 0, 1], logits[:, 0, 0, 0, 2])


# --- downsampling ------------------------------------------------------------------------------------------

@pytest.mark.parametrize("cls,args", [(SCDown, (3, 2)), (ADown, ()), (RFCAConv, (3, 2))])
@pytest.mark.parametrize("hw", [(16, 16), (10, 14)])
def test_downsamplers_halve_h_and_w(cls, args, hw):
    m = cls(32, 64, *args)
    y = m(torch.randn(2, 32, *hw))
    assert y.shape == (2, 64, hw[0] // 2, hw[1] // 2)


def test_scdown_decouples_channels_from_resolution():
    m = SCDown(64, 128, 3, 2)
    conv = Conv(64, 128, 3, 2)
    # 1x1 pointwise (64*128) + 3x3 depthwise (128*9) + two BNs, against a full 3x3 conv (64*128*9)
    assert n_params(m) == 64 * 128 + 128 * 9 + 2 * (2 * 128)
    assert n_params(m) < n_params(conv) / 7
    assert m.cv2.conv.groups == 128 and isinstance(m.cv2.act, nn.Identity)


def test_adown_splits_channels_between_conv_and_maxpool_paths():
    m = ADown(64, 128)
    assert m.cv1.conv.in_channels == 32 and m.cv1.conv.stride == (2, 2) and m.cv1.conv.kernel_size == (3, 3)
    assert m.cv2.conv.in_channels == 32 and m.cv2.conv.kernel_size == (1, 1)
    assert n_params(m) < n_params(Conv(64, 128, 3, 2)) / 2


def test_rfcaconv_unfolds_receptive_fields_and_fuses():
    torch.manual_seed(0)
    m = RFCAConv(16, 24, 3, 2)
    x = torch.randn(2, 16, 10, 12)
    fields = m.receptive_fields(x)
    assert fields.shape == (2, 16, 5 * 3, 6 * 3)  # one 3x3 patch per output position
    assert m.conv.conv.stride == (3, 3)  # the final conv reads each patch exactly once
    assert fused_matches(m, x)


# --- YOLOv10 -----------------------------------------------------------------------------------------------

def test_repvggdw_fuses_into_one_7x7_depthwise_conv():
    torch.manual_seed(0)
    m = RepVGGDW(24)
    x = torch.randn(2, 24, 11, 9)
    assert fused_matches(m, x)
    assert m.conv1 is None and m.conv.conv.kernel_size == (7, 7)


def test_cib_and_c2fcib_shapes_and_residual():
    torch.manual_seed(0)
    cib = CIB(32, 32, shortcut=True, lk=True)
    assert cib.add and isinstance(cib.cv1[2], RepVGGDW)
    assert not CIB(32, 48).add
    m = C2fCIB(32, 64, n=2, shortcut=True, lk=False)
    assert all(isinstance(b, CIB) for b in m.m) and len(m.m) == 2
    assert m(torch.randn(1, 32, 8, 8)).shape == (1, 64, 8, 8)


def test_psa_keeps_channels_and_attends_on_half():
    torch.manual_seed(0)
    m = PSA(128, 128)
    assert m.c == 64 and m.attn.num_heads == 1
    x = torch.randn(1, 128, 5, 7)
    assert m(x).shape == x.shape
    with pytest.raises(ValueError):
        PSA(128, 64)


def test_attention_non_square():
    torch.manual_seed(0)
    m = Attention(64, num_heads=2)
    assert m.key_dim == 16 and m.head_dim == 32
    assert m(torch.randn(2, 64, 3, 8)).shape == (2, 64, 3, 8)


@pytest.fixture()
def v10_head():
    torch.manual_seed(0)
    head = v10Detect(nc=3, ch=(16, 32, 64))
    head.stride = torch.tensor([8.0, 16.0, 32.0])
    head.bias_init()
    return head


def feats(requires_grad=False):
    return [torch.randn(2, c, s, s, requires_grad=requires_grad) for c, s in ((16, 8), (32, 4), (64, 2))]


def test_v10detect_train_returns_both_branches(v10_head):
    out = v10_head.train()(feats())
    assert set(out) == {"one2many", "one2one"}
    for maps in out.values():
        assert [tuple(m.shape) for m in maps] == [(2, 67, 8, 8), (2, 67, 4, 4), (2, 67, 2, 2)]


def test_v10detect_one2one_branch_does_not_steer_features(v10_head):
    x = feats(requires_grad=True)
    out = v10_head.train()(x)
    sum(m.square().mean() for m in out["one2one"]).backward()
    assert all(xi.grad is None for xi in x)  # one-to-one gradients stop at the head (detached inputs)
    assert v10_head.one2one_cv2[0][0].conv.weight.grad.abs().sum() > 0


def test_v10detect_one2one_gradients_reach_the_features_when_not_detached(v10_head):
    v10_head.detach_one2one = False  # train setting o2o_detach: false (optimizer auto's short runs)
    x = feats(requires_grad=True)
    out = v10_head.train()(x)
    sum(m.square().mean() for m in out["one2one"]).backward()
    assert all(xi.grad is not None and xi.grad.abs().sum() > 0 for xi in x)
    assert v10_head.cv2[0][0].conv.weight.grad is None  # still only the one-to-one branch's own weights


def test_v10detect_eval_is_one2one_and_fuse_drops_one2many(v10_head):
    randomize_bn(v10_head).eval()
    x = feats()
    with torch.no_grad():
        y = v10_head(x)
        expected = v10_head.decode(v10_head.forward_maps(x, v10_head.one2one_cv2, v10_head.one2one_cv3))
        v10_head.eval_one2many = False
        y_skip = v10_head(x)
        before = n_params(v10_head)
        fused = copy.deepcopy(v10_head).fuse()
        y_fused = fused(x)
    assert y.shape == (2, 4 + 3, 64 + 16 + 4)
    assert torch.equal(y, expected) and torch.equal(y, y_skip) and torch.equal(y, y_fused)
    assert fused.cv2 is None and n_params(fused) < before
    with pytest.raises(RuntimeError, match="fused"):
        fused.train()(x)
