"""Training BatchNorm for channels-last CPU maps, run as BatchNorm of a wider view: same maths, a fast kernel.

PyTorch's CPU BatchNorm for channels-last maps is fast when the channel count fills AVX-512 vectors
(a multiple of 16 floats) and several times slower otherwise: on an AMD EPYC (Zen 5), 2 threads, an
8x36x80x80 map took 0.86 ms forward and 1.36 ms backward against 0.36 / 0.45 ms for 8x48x80x80, and
8x24x160x160 3.0 / 6.7 ms. GhostNetV2's backbone is full of such widths (8, 12, 24, 36, 60, 92, 100, 120,
...), so its BatchNorms cost more than its convolutions.

A channels-last (N, C, H, W) map is an (N, H, W, C) array in memory, which is also the (N, H, W/g, g*C)
array of a map with g*C channels (g neighbouring pixels side by side): a free view. With
``g = 16 / gcd(C, 16)`` the wide view has a multiple of 16 channels. The statistics of each true channel
are those of its g copies combined (the same count each: mean of the means, law of total variance), and
the normalisation and the gradients are per-channel affine maps of x and dy, which the kernels' inference
forms (``training=False``: no reduction over the batch) compute on the wide view at full speed:

- forward: per-copy mean and variance of the wide view (one read), combined; then the output
  as inference BatchNorm with the combined statistics; the running statistics updated as
  ``nn.BatchNorm2d`` does (momentum, unbiased variance, ``num_batches_tracked``).
- backward: the inference backward with the same statistics gives the per-copy sums of ``dy`` and
  ``dy * xhat`` (the bias and weight gradients, combined); the input gradient is then
  ``a * dy + k * (x - mean) + c`` per channel (``a = w * invstd``; the last two: the terms the batch
  statistics add), in two passes: the inference kernel computes ``k * (x - mean) + c`` (an affine map of x
  with the same mean and variance), then one ``addcmul_`` adds ``a * dy``.

A BF16 map (what a dense conv hands BatchNorm under autocast) is normalised the same way with FP32
statistics and FP32 parameter gradients; its input gradient is computed in BF16 storage (each pass
reads and writes BF16 and computes in FP32 inside, as ATen's BF16 kernels do): the statistics' term rounded
once, then ``a`` (rounded to BF16) times ``dy`` added and rounded again, within the rounding that ``dy``
already carries. FP32 arithmetic on FP32 copies moved 1.5x the bytes of the FP32 path and made the BF16
backward slower than the FP32 one (GNV2's backbone, b8 @ 320: 51 ms of BatchNorm backward against 39 ms;
27 ms now, AMD EPYC, Zen 5). Outputs and gradients equal ``F.batch_norm``'s to float
rounding (the sums run in another order; ``tests/train/test_wide_batchnorm.py`` states the bound);
parameters, buffers and state_dict are the module's own. The choice is a pure function of the map's shape and layout (maps under ``MIN_PIXELS`` pixels,
where the view's fixed cost outweighs the gain, keep the stock kernel), never a timing.
"""

import math

import torch
from torch import nn

from gnv2.train.layout import channels_last_cpu_map

LANES = 16  # FP32 lanes of an AVX-512 vector; on AVX2 (8 lanes) a multiple of 16 is a multiple of 8 as well
# The wide view's fixed cost (a dozen small ops, ~0.2 ms a step forward and backward) beats the stock kernel's
# per-pixel tail from about 1500-2000 pixels (N*H*W) on: 8x36x20x20 took 0.76x the stock time, 16x12x32x32 0.28x,
# but 16x100x8x8 1.12x and 8x120x10x10 1.58x (AMD EPYC, Zen 5, 2 threads). Smaller maps keep the stock kernel.
MIN_PIXELS = 2048


def widen_factor(channels: int) -> int:
    """How many neighbouring pixels to lay side by side so that ``channels`` copies fill whole vectors."""
    return LANES // math.gcd(int(channels), LANES)


def _wide(x, g):
    """The (N, g*C, H, W/g) view of the dense channels-last map ``x`` (one view op: the step makes ~60 a BatchNorm)."""
    n, c, h, w = x.shape
    return x.as_strided((n, c * g, h, w // g), (h * w * c, 1, w * c, c * g))


def _narrow(y, c):
    """The (N, C, H, W) view of the dense channels-last wide map ``y``."""
    n, cg, h, wg = y.shape
    w = wg * (cg // c)
    return y.as_strided((n, c, h, w), (h * w * c, 1, w * c, c))


def _channels_last(t):
    return t.contiguous(memory_format=torch.channels_last)


def wide_stats(x, g):
    """(mean, biased variance) per channel of ``x``, from the per-copy statistics of its wide view.

    ``batch_norm_update_stats`` reads the map once and writes nothing else (the training kernel also writes a
    normalised map, which the output pass would discard): 0.37 against 0.98 ms for 8x24x160x160 FP32, 0.27
    against 0.46 ms for 8x72x80x80 BF16. Its running-statistics arguments are FP32 scratch (momentum 0),
    which makes its statistics FP32 for a BF16 map too."""
    c = x.shape[1]
    scratch = torch.zeros(2, c * g, dtype=torch.float32)
    mean_p, var_p = torch.batch_norm_update_stats(_wide(x, g), scratch[0], scratch[1], 0.0)
    between, mean = torch.var_mean(mean_p.view(g, c), 0, correction=0)  # law of total variance, equal counts
    return mean, var_p.view(g, c).mean(0) + between


class _WideBatchNorm(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x, weight, bias, mean, var, eps, g):
        w, b, m, v = torch.stack((weight, bias, mean, var)).repeat(1, g).unbind(0)  # one repeat: tiled
        y = torch.native_batch_norm(_wide(x, g), w, b, m, v, False, 0.0, eps)[0]
        ctx.save_for_backward(x, weight, var, m, v)  # the tiled statistics too: fewer small ops backward
        ctx.eps, ctx.g = eps, g
        return _narrow(_channels_last(y), x.shape[1])

    @staticmethod
    def backward(ctx, dy):
        x, weight, var, m, v = ctx.saved_tensors
        g, c = ctx.g, x.shape[1]
        count = x.numel() // c
        xw, dyw = _wide(x, g), _wide(_channels_last(dy), g)
        _, dw_p, db_p = torch.ops.aten.native_batch_norm_backward(  # the per-copy sums only: one read of dy and x
            dyw, xw, None, m, v, None, None, False, ctx.eps, [False, True, True])
        sums = torch.stack((dw_p, db_p)).view(2, g, c).sum(1)  # (weight, bias) gradients
        a = weight * (var + ctx.eps).rsqrt()
        kx, c0, a = torch.cat((sums * (a / -count), a[None])).repeat(1, g).unbind(0)
        # k * (x - mean) + c as inference BatchNorm of x (weight k * sqrt(var + eps)), in x's dtype; then + a * dy
        grad_x = _channels_last(torch.native_batch_norm(xw, kx, c0, m, v, False, 0.0, ctx.eps)[0])
        grad_x.addcmul_(dyw, a.to(x.dtype).view(1, -1, 1, 1))  # one dtype: ATen's vectorised kernel
        return _narrow(grad_x, c), sums[0], sums[1], None, None, None, None


def wide_eligible(bn: nn.BatchNorm2d, x: torch.Tensor) -> bool:
    """Training-mode FP32 or BF16 channels-last CPU map of at least MIN_PIXELS pixels whose width the wide view
    divides, in an affine BatchNorm with running statistics."""
    if not (bn.training and bn.affine and bn.track_running_stats and x.dtype in (torch.float32, torch.bfloat16)
            and channels_last_cpu_map(x)):
        return False
    n, c, h, w = x.shape
    g = widen_factor(c)
    return g > 1 and w % g == 0 and n * h * w >= MIN_PIXELS


class WideBatchNorm2d(nn.BatchNorm2d):
    """``nn.BatchNorm2d`` (same parameters, buffers and state_dict) whose channels-last CPU training forward
    normalises through the wide view; anything else runs the stock forward."""

    def forward(self, x):
        if not wide_eligible(self, x):
            return super().forward(x)
        self.num_batches_tracked.add_(1)
        momentum = 1.0 / float(self.num_batches_tracked) if self.momentum is None else self.momentum
        g = widen_factor(x.shape[1])
        with torch.no_grad():
            mean, var = wide_stats(x, g)
            count = x.numel() // x.shape[1]
            self.running_mean.lerp_(mean, momentum)
            self.running_var.lerp_(var * (count / max(count - 1, 1)), momentum)
        return _WideBatchNorm.apply(x, self.weight, self.bias, mean, var, self.eps, g)


def use_wide_batchnorm(model: nn.Module) -> int:
    """Switch every plain ``nn.BatchNorm2d`` of ``model`` to ``WideBatchNorm2d`` in place; returns how many.

    Only the class changes (parameters, buffers, optimizer state, state_dict keys, hooks untouched); a
    SyncBatchNorm is left alone. Call it before wrapping the model in DDP.
    """
    n = 0
    for module in model.modules():
        if type(module) is nn.BatchNorm2d:
            module.__class__ = WideBatchNorm2d
            n += 1
    return n


def describe_wide(count: int, device_type: str) -> str:
    """One line for the log: how many BatchNorms take the wide view, and where it applies."""
    if device_type != "cpu" or not count:
        return "batchnorm: stock kernels"
    return (f"batchnorm: wide view for channels-last CPU maps of {MIN_PIXELS}+ pixels whose width is not a "
            f"multiple of {LANES} ({count} BatchNorm2d; stock kernel elsewhere)")
