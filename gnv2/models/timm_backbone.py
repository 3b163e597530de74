"""Any timm model as a backbone row, so users can start from ImageNet-pretrained weights.

Rows (the first row of a backbone; ``Index`` rows then pick P3/P4/P5), in the backbone row signature
``[name (in the width's place), taps, pretrained]``:
    - [-1, 1, TimmBackbone, [resnet18, null, True]]   # taps null: the first map at each of strides 8, 16, 32
    - [-1, 1, timm:resnet18, [[2, 3, 4], True]]       # the same, the name bound by the prefix

The model is created with ``features_only=True``; taps index its ``feature_info`` maps. timm is an optional
extra (``pip install 'gnv2[timm]'``); nothing else in gnv2 needs it. ``pretrained`` defaults to False:
downloading weights is something a user asks for, never a side effect.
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
    """A timm ``features_only`` model returning its ``taps`` maps (default: the first at strides 8, 16, 32).

    timm runs its own stages, so only ``forward`` differs from the other backbones: it taps timm's maps.
    """

    def __init__(self, name, taps=None, pretrained=False):
        super().__init__()
        timm = import_timm()
        self.body = timm.create_model(str(name), pretrained=bool(pretrained), features_only=True)
        self.pretrained = bool(pretrained)  # starts trained: optimizer auto's backbone_lr leaves it alone
        reductions = list(self.body.feature_info.reduction())
        self.channels = list(self.body.feature_info.channels())
        if taps is None:
            missing = [s for s in (8, 16, 32) if s not in reductions]
            if missing:
                raise ValueError(f"timm model {name!r} has no feature maps at stride {missing} (it has {reductions})")
            taps = [reductions.index(s) for s in (8, 16, 32)]
        self.taps = tuple(int(t) for t in taps)

    def forward(self, x):
        feats = self.body(x)
        return [feats[i] for i in self.taps]


class TimmRow:
    """What a ``timm:<name>`` row resolves to: TimmBackbone with the name bound, args = [taps, pretrained]."""

    def __init__(self, name):
        self.name = name

    def from_row(self, ch, args, n, scale):
        return TimmBackbone.from_row(ch, [self.name, *args], n, scale)


register_prefix("timm", TimmRow)
