"""Building a model must not touch BatchNorm statistics: the stride dry run used to reset every BN to 0 / 1,
wiping the ImageNet statistics a ``pretrained: true`` backbone had just loaded (issue 21)."""

import torch
from torch import nn

from gnv2.models.registry import WholeBackbone, register_prefix
from gnv2.models.zoo import build_model


def _stage(c1, c2):
    return nn.Sequential(nn.Conv2d(c1, c2, 3, 2, 1, bias=False), nn.BatchNorm2d(c2), nn.SiLU())


class PretrainedStyleBackbone(WholeBackbone, nn.Module):
    """Five stride-2 stages (taps at strides 8/16/32) whose BN statistics are set as a pretrained load sets them."""

    def __init__(self, taps=(2, 3, 4)):
        super().__init__()
        self.channels = [8, 16, 16, 24, 32]
        self.stem = nn.Identity()
        widths = [3, *self.channels]
        self.blocks = nn.ModuleList(_stage(widths[i], widths[i + 1]) for i in range(5))
        self.taps = tuple(taps)
        g = torch.Generator().manual_seed(21)
        for m in self.modules():
            if isinstance(m, nn.BatchNorm2d):
                m.running_mean.copy_(torch.randn(m.num_features, generator=g))
                m.running_var.copy_(torch.rand(m.num_features, generator=g) + 0.5)
                m.num_batches_tracked.fill_(1234)


class _Row:
    def __init__(self, name):
        pass

    def from_row(self, ch, args, n, scale):
        return PretrainedStyleBackbone.from_row(ch, args, n, scale)


register_prefix("test-pretrained", _Row)

MODEL_YAML = """\
nc: 2
backbone:
  - [-1, 1, test-pretrained:tiny, [[2, 3, 4]]]
  - [0, 1, Index, [0]]
  - [0, 1, Index, [1]]
  - [0, 1, Index, [2]]
head:
  - [[1, 2, 3], 1, Detect, [nc]]
"""


def _bn_stats(model):
    return [(name, b.clone()) for m_name, m in model.named_modules() if isinstance(m, nn.BatchNorm2d)
            for name, b in ((f"{m_name}.{k}", v) for k, v in m.named_buffers(recurse=False))]


def test_pretrained_backbone_keeps_its_bn_statistics(tmp_path):
    path = tmp_path / "pretrained.yaml"
    path.write_text(MODEL_YAML)
    expected = [b.clone() for m in PretrainedStyleBackbone().modules() if isinstance(m, nn.BatchNorm2d)
                for b in (m.running_mean, m.running_var, m.num_batches_tracked)]
    model = build_model(path)
    got = [b for m in model.layers[0].modules() if isinstance(m, nn.BatchNorm2d)
           for b in (m.running_mean, m.running_var, m.num_batches_tracked)]
    assert len(got) == len(expected) == 15
    for a, b in zip(got, expected):
        assert torch.equal(a, b)
    assert model.stride.tolist() == [8.0, 16.0, 32.0]  # the dry run still measured the strides
    assert model.training


def test_fresh_zoo_model_keeps_default_bn_statistics():
    model = build_model("yolov8n")
    stats = _bn_stats(model)
    assert len(stats) > 50
    for name, b in stats:
        if name.endswith("running_mean"):
            assert torch.equal(b, torch.zeros_like(b)), name
        elif name.endswith("running_var"):
            assert torch.equal(b, torch.ones_like(b)), name
        else:
            assert int(b) == 0, name
    assert model.stride.tolist() == [8.0, 16.0, 32.0]
