"""Global average pooling of channels-last CPU training maps whose input gradient stays channels-last.

``nn.AdaptiveAvgPool2d(1)`` (squeeze-excite and CBAM gates) is a mean over H and W; its backward spreads
each (N, C, 1, 1) gradient over the map as a fresh NCHW-contiguous tensor. The map's other gradient (the
gated product's) is channels-last, and adding the two in mixed layouts is a strided loop: 8x672x20x20 BF16
took 2.2 ms against 0.2 ms for the same sum of two channels-last tensors (AMD EPYC, Zen 5, 2 threads),
about 5 ms of a GNV2 BF16 training step over its squeeze-excite gates. Here the spread gradient is written
channels-last: the same values bit for bit (``g / (H*W)`` at every pixel), the forward is the stock one, and
only the class changes (no parameters; state_dict, hooks and export untouched). NCHW maps, evaluation and
other output sizes run the stock module. A pure function of the map's layout, never a timing.
"""

import torch
import torch.nn.functional as F
from torch import nn

from gnv2.train.layout import channels_last_cpu_map


class _GlobalMean(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x):
        ctx.shape = x.shape
        return F.adaptive_avg_pool2d(x, 1)  # the stock forward: same values and strides

    @staticmethod
    def backward(ctx, g):
        n, c, h, w = ctx.shape
        return (g / (h * w)).expand(n, c, h, w).contiguous(memory_format=torch.channels_last)


def _global(pool: nn.AdaptiveAvgPool2d) -> bool:
    size = pool.output_size
    return all(s == 1 for s in (size if isinstance(size, tuple) else (size,)))


def takes_channels_last_grad(x: torch.Tensor) -> bool:
    """A training step's channels-last CPU map that needs a gradient."""
    return torch.is_grad_enabled() and x.requires_grad and channels_last_cpu_map(x)


class GlobalAvgPoolCL(nn.AdaptiveAvgPool2d):
    """``nn.AdaptiveAvgPool2d(1)`` whose channels-last CPU training backward writes a channels-last gradient."""

    def forward(self, x):
        if self.training and takes_channels_last_grad(x):
            return _GlobalMean.apply(x)
        return super().forward(x)


def use_channels_last_pool_grads(model: nn.Module) -> int:
    """Switch every plain global ``nn.AdaptiveAvgPool2d`` of ``model`` to ``GlobalAvgPoolCL`` in place; how many."""
    pools = [m for m in model.modules() if type(m) is nn.AdaptiveAvgPool2d and _global(m)]
    for m in pools:
        m.__class__ = GlobalAvgPoolCL
    return len(pools)
