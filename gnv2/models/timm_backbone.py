"""Any timm model as a backbone row, so users can start from ImageNet-pretrained weights.

Rows (the first row of a backbone; ``Index`` rows then pick P3/P4/P5):
    - [-1, 1, timm:resnet18, [True]]            # args: [pretrained]
    - [-1, 1, TimmBackbone, [resnet18, True]]   # the same, with the name as an argument

The model is created with ``features_only=True`` and the maps whose ``feature_info`` reduction is 8, 16 and
32 are returned. timm is an optional extra (``pip install 'gnv2[timm]'``); nothing else in gnv2 needs it.
``pretrained`` defaults to False: downloading weights is something a user asks for, never a side effect.
"""

from torch import nn

from gnv2.models.registry import WholeBackbone, register, register_prefix
from gnv2.utils.errors import UnsupportedError


def import_timm():
    try:
        import timm
    except ImportError:
        raise UnsupportedError(
            "timm is not installed; `pip install 'gnv2[timm]'` to use timm:<name> backbones"
        ) from None
    return timm


@register
class TimmBackbone(WholeBackbone, nn.Module):
    """A timm ``features_only`` model returning its stride ``strides`` maps (default 8, 16, 32)."""

    def __init__(self, name, pretrained=False, strides=(8, 16, 32)):
        super().__init__()
        timm = import_timm()
        self.body = timm.create_model(str(name), pretrained=bool(pretrained), features_only=True)
        reductions = list(self.body.feature_info.reduction())
        missing = [s for s in strides if s not in reductions]
        if missing:
            raise ValueError(f"timm model {name!r} has no feature maps at stride {missing} (it has {reductions})")
        self.picks = [reductions.index(s) for s in strides]
        all_channels = list(self.body.feature_info.channels())
        self.channels = [all_channels[i] for i in self.picks]

    def forward(self, x):
        feats = self.body(x)
        return [feats[i] for i in self.picks]


class TimmRow:
    """What a ``timm:<name>`` row resolves to: TimmBackbone with the name bound, args = [pretrained]."""

    def __init__(self, name):
        self.name = name

    def from_row(self, ch, args, n, scale):
        return TimmBackbone.from_row(ch, [self.name, *args], n, scale)


register_prefix("timm", TimmRow)
