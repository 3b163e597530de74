"""Backbone families: GhostNetV2, VanillaNet, EfficientNet and the optional timm row, checked against the
figures their papers publish (params, FLOPs, stage widths) and their defining properties."""

import sys
import types

import pytest
import torch
from torch import nn

from gnv2 import build_model
from gnv2.models.efficientnet import MBConv, EfficientNet
from gnv2.models.ghostnetv2 import C2fGhostV2, GhostBottleneckV2, GhostConvV2, GhostNetV2
from gnv2.models.layers import round_channels
from gnv2.models.registry import get_module
from gnv2.models.vanillanet import VanillaBlock, VanillaNet
from gnv2.utils.errors import ConfigError
from zoo_testing import fused_matches, n_params, one_torch_thread  # noqa: F401


def conv_macs(model, x):
    """Multiply-accumulates of every Conv2d on input x (the FLOPs convention of the GhostNet papers)."""
    total = []

    def hook(m, inp, out):
        total.append(out.numel() * (m.in_channels // m.groups) * m.kernel_size[0] * m.kernel_size[1])

    handles = [m.register_forward_hook(hook) for m in model.modules() if isinstance(m, nn.Conv2d)]
    with torch.no_grad():
        model.eval()(x)
    for h in handles:
        h.remove()
    return sum(total)


# --- GhostNetV2 --------------------------------------------------------------------------------------------

def test_ghostconvv2_shapes_and_dfc_gate():
    torch.manual_seed(0)
    m = GhostConvV2(16, 27, k=1, s=2).eval()  # odd width: primary ceil(27/2) = 14, cheap 14, keep 27
    x = torch.randn(2, 16, 12, 10)
    assert m(x).shape == (2, 27, 6, 5)
    gate = m.gate(torch.randn(2, 16, 16, 16))
    assert gate.shape == (2, 27, 8, 8) and gate.min() > 0 and gate.max() < 1
    # the paper's gate is computed on a 2x average-pooled map and nearest-upsampled: constant on 2x2 cells
    assert torch.equal(gate[..., 0::2, 0::2], gate[..., 1::2, 1::2])
    full = GhostConvV2(16, 27, k=1, s=1, dfc_down=1).eval()
    assert n_params(full) == n_params(GhostConvV2(16, 27))  # same weights, gate at full resolution
    g = full.gate(torch.randn(1, 16, 8, 8))
    assert not torch.equal(g[..., 0::2, 0::2], g[..., 1::2, 1::2])


def test_ghostconvv2_without_dfc_is_the_v1_ghost_module():
    torch.manual_seed(0)
    m = GhostConvV2(8, 16, dfc=False).eval()
    x = torch.randn(1, 8, 6, 6)
    y1 = m.primary(x)
    assert torch.equal(m(x), torch.cat((y1, m.cheap(y1)), 1))
    assert fused_matches(GhostConvV2(8, 16), x)


def test_ghost_bottleneck_stride_and_shortcuts():
    torch.manual_seed(0)
    down = GhostBottleneckV2(16, 48, 24, k=3, s=2, se_ratio=0.25)
    assert down(torch.randn(1, 16, 16, 16)).shape == (1, 24, 8, 8)
    assert isinstance(down.shortcut, nn.Sequential)
    same = GhostBottleneckV2(24, 72, 24)
    assert isinstance(same.shortcut, nn.Identity) and same.ghost2.dfc is None  # DFC on the expansion only
    m = C2fGhostV2(32, 64, n=2, shortcut=True)
    assert all(isinstance(b, GhostBottleneckV2) for b in m.m)
    assert m(torch.randn(1, 32, 8, 8)).shape == (1, 64, 8, 8)


def test_se_widths_follow_ghostnet_rounding():
    # GhostNet rounds SE widths to the nearest multiple of 4: 72/4 -> 20, 120/4 -> 32, 672/4 -> 168
    assert [round_channels(c * 0.25, 4) for c in (72, 120, 480, 672)] == [20, 32, 120, 168]


def test_ghostnetv2_1x_matches_the_paper():
    """GhostNetV2 1.0x: 6.1 M params and 167 M FLOPs at 224 (Tang et al. 2022, Table 1), classifier included."""
    full = GhostNetV2(1.0, taps=(4, 10, 15))
    head_params = (160 * 960 + 2 * 960) + (960 * 1280 + 1280) + (1280 * 1000 + 1000)  # conv+BN, conv_head, fc
    head_macs = 160 * 960 * 7 * 7 + 960 * 1280 + 1280 * 1000
    assert 6.1e6 < n_params(full) + head_params < 6.2e6
    macs = conv_macs(full, torch.zeros(1, 3, 224, 224)) + head_macs
    assert abs(macs / 167e6 - 1) < 0.005, macs
    blocks = list(full.blocks)
    assert [b.ghost1.dfc is None for b in blocks[:3]] == [True, True, False]  # first two blocks: no DFC


def test_ghostnetv2_feature_extractor_taps():
    torch.manual_seed(0)
    m = GhostNetV2()  # up to the first stride-32 block; taps 4 / 10 / 11
    maps = m(torch.zeros(1, 3, 128, 96))
    assert [tuple(t.shape[1:]) for t in maps] == [(40, 16, 12), (112, 8, 6), (160, 4, 3)]
    assert 1.2e6 < n_params(m) < 1.3e6  # the measured fact: about 1.25 M params
    assert len(m.blocks) == 12


# --- VanillaNet --------------------------------------------------------------------------------------------

def test_vanillanet_fused_deploy_form_equals_training_form():
    torch.manual_seed(0)
    m = VanillaNet(0.0625)
    x = torch.rand(1, 3, 64, 64)
    assert fused_matches(m, x)
    blocks = [b for b in m.modules() if isinstance(b, VanillaBlock)]
    assert all(b.conv2 is None for b in blocks)  # each conv pair merged: one conv + one activation per stage
    assert sum(isinstance(c, nn.Conv2d) for c in m.modules()) == 2 * len(blocks)


def test_vanillanet_series_activation_and_strides():
    m = VanillaNet(0.125)
    maps = m(torch.zeros(1, 3, 64, 96))
    assert [tuple(t.shape[1:]) for t in maps] == [(128, 8, 12), (256, 4, 6), (512, 2, 3)]
    act = m.blocks[0].act
    assert act.mix.conv.kernel_size == (7, 7) and act.mix.conv.groups == 128  # n=3: (2n+1)^2 depthwise


# --- EfficientNet ------------------------------------------------------------------------------------------

def test_efficientnet_b0_stage_table_matches_published_size():
    """EfficientNet-B0 has 5,288,548 params; minus its 1280-ch head conv (+BN) and 1000-way classifier."""
    m = EfficientNet(1.0)  # taps 2 / 4 / 6: all seven stages, at depth 1.0
    assert m.channels == [16, 24, 40, 80, 112, 192, 320]
    assert n_params(m) == 5_288_548 - (320 * 1280 + 2 * 1280) - (1280 * 1000 + 1000)
    maps = m(torch.zeros(1, 3, 64, 64))
    assert [tuple(t.shape[1:]) for t in maps] == [(40, 8, 8), (112, 4, 4), (320, 2, 2)]


def test_mbconv_se_width_and_residual():
    b = MBConv(24, 24, k=3, s=1, expand=6)
    assert b.residual and b.se.reduce.out_channels == 6  # SE bottleneck: a quarter of the block's input width
    assert b.se.reduce.in_channels == 144
    assert not MBConv(24, 40, k=5, s=2).residual


# --- the one row signature -------------------------------------------------------------------------------

def test_every_backbone_row_is_width_then_taps_and_returns_the_tapped_blocks():
    import inspect

    from gnv2.models.registry import WholeBackbone, registered_names

    rows = [get_module(n) for n in registered_names() if issubclass(get_module(n), WholeBackbone)]
    assert sorted(b.__name__ for b in rows) == ["EfficientNet", "GhostNetV2", "TimmBackbone", "VanillaNet"]
    assert all(list(inspect.signature(b.__init__).parameters)[2] == "taps" for b in rows)
    torch.manual_seed(0)
    for m in (GhostNetV2(0.5, (2, 4)), EfficientNet(0.25, (1, 3)), VanillaNet(0.0625, (0, 2))):
        x = torch.rand(1, 3, 64, 64)
        maps = m.eval()(x)
        assert len(maps) == 2 and [t.shape[1] for t in maps] == m.tap_channels
        with torch.no_grad():  # the taps are the outputs of those blocks, run in order after the stem
            y, outs = m.stem(x), []
            for block in m.blocks:
                y = block(y)
                outs.append(y)
            assert all(torch.equal(a, outs[i]) for a, i in zip(maps, m.taps))


# --- timm (optional) ---------------------------------------------------------------------------------------

TIMM_YAML = """nc: 2
backbone:
  - [-1, 1, timm:fakenet, [[2, 3, 4], False]]
  - [0, 1, Index, [0]]
  - [0, 1, Index, [1]]
  - [0, 1, Index, [2]]
head:
  - [[1, 2, 3], 1, Detect, [nc]]
"""


class FakeFeatures(nn.Module):
    """Stand-in for a timm features_only model: maps at strides 2..32 and timm's feature_info API."""

    def __init__(self):
        super().__init__()
        widths = [3, 8, 16, 24, 32, 48]
        self.convs = nn.ModuleList(nn.Conv2d(c1, c2, 3, 2, 1) for c1, c2 in zip(widths, widths[1:]))
        self.feature_info = types.SimpleNamespace(reduction=lambda: [2, 4, 8, 16, 32], channels=lambda: widths[1:])

    def forward(self, x):
        out = []
        for conv in self.convs:
            x = conv(x)
            out.append(x)
        return out


def test_timm_row_without_timm_is_a_clear_config_error(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "timm", None)  # import fails as if timm were not installed
    path = tmp_path / "t.yaml"
    path.write_text(TIMM_YAML)
    with pytest.raises(ConfigError, match="timm is not installed"):
        build_model(str(path))


def test_timm_row_taps_its_maps_like_every_backbone_row(tmp_path, monkeypatch):
    calls = []
    fake = types.SimpleNamespace(create_model=lambda name, **kw: calls.append((name, kw)) or FakeFeatures())
    monkeypatch.setitem(sys.modules, "timm", fake)
    path = tmp_path / "t.yaml"
    path.write_text(TIMM_YAML)
    m = build_model(str(path))
    assert calls[0] == ("fakenet", {"pretrained": False, "features_only": True})
    assert m.layers[0].tap_channels == [24, 32, 48] and m.stride.tolist() == [8.0, 16.0, 32.0]
    from gnv2.models.timm_backbone import TimmBackbone

    default = TimmBackbone("fakenet")  # taps None: the first map at each of strides 8, 16, 32
    assert default.taps == (2, 3, 4) and [t.shape[1] for t in default(torch.zeros(1, 3, 64, 64))] == [24, 32, 48]
    assert get_module("timm:anything") is not None and get_module("nottimm:x") is None


def test_real_timm_backbone():
    pytest.importorskip("timm", reason="timm is an optional extra (pip install 'gnv2[timm]')")
    from gnv2.models.timm_backbone import TimmBackbone

    m = TimmBackbone("resnet18", pretrained=False)
    assert m.tap_channels == [128, 256, 512]
    assert [t.shape[-1] for t in m(torch.zeros(1, 3, 64, 64))] == [8, 4, 2]
