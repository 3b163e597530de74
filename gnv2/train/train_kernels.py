"""Faster CPU kernels for the convolutions of a training step: Winograd 3x3 and row depthwise.

On a CPU the training step is convolution-bound: oneDNN already runs YOLOv8's convs forward and
backward at the machine's FMA peak (about what a large sgemm reaches), so a faster step needs fewer
multiplies, not a better schedule. NNPACK (built into PyTorch's CPU wheels) computes 3x3 stride-1
convolutions with Winograd transforms, about 1.3-1.5x faster than direct convolution here. Such a conv
is used for the forward pass and for the input gradient (the gradient of a 3x3 stride-1 'same' conv is
the same conv with the kernel flipped and transposed); the weight gradient stays with oneDNN.

Winograd rounds differently from direct convolution (relative error ~1e-4 on random weights, the size
cuDNN's own Winograd training kernels make), so it is used only while training with gradients enabled:
evaluation, validation, export and parity checks always run the direct kernel.

NNPACK's thread pool and PyTorch's OpenMP pool share the cores: OpenMP threads that spin after each
parallel region starve NNPACK's threads on a small machine (``gnv2 train`` and ``gnv2 ablate`` start
OpenMP with a short spin, ``GOMP_SPINCOUNT=10000``, for the dataloader workers' sake as well). Both fast
sets are used only when a run names them (``conv_kernel``, see ``gnv2.train.kernel_choice``).

Row depthwise convs (1 x k, the horizontal half of GhostNetV2's DFC attention) hit a slow oneDNN path
for their weight gradient (here 35 ms where the input gradient takes 5 ms on an 8x72x80x80 map); the
same gradient computed as the k x 1 conv of the transposed maps takes oneDNN's fast path. That is the
same sum in another order (so other bits than the direct kernel's, as Winograd's), which is why it too
is used only when named. Channels-last maps need no transposed copies: every training run takes the
k x 1 conv of their rows' view (``gnv2.train.row_view``), so this set changes only NCHW runs.
"""

import torch
from torch import nn

from gnv2.train.row_view import RowViewConv2d, is_row_depthwise, takes_row_view


def winograd_available() -> bool:
    """True when this torch build has NNPACK (the call also initialises it)."""
    return bool(torch.backends.nnpack.is_available())


def _nnpack_conv3x3(x, weight):
    bias = weight.new_zeros(weight.shape[0])
    return torch._nnpack_spatial_convolution(x.contiguous(), weight.contiguous(), bias, [1, 1], [1, 1])


def _direct_grads(grad, x, weight, mask):
    """oneDNN's (input, weight) gradients of the 3x3 stride-1 'same' conv, only those in ``mask``."""
    return torch.ops.aten.convolution_backward(
        grad, x, weight, None, [1, 1], [1, 1], [1, 1], False, [0, 0], 1, mask + [False])[:2]


class _Winograd3x3(torch.autograd.Function):
    """y = conv3x3(x, w), stride 1, padding 1, no bias; Winograd forward and input gradient."""

    @staticmethod
    def forward(ctx, x, weight):
        ctx.save_for_backward(x, weight)
        return _nnpack_conv3x3(x, weight)

    @staticmethod
    def backward(ctx, grad):
        x, weight = ctx.saved_tensors
        grad = grad.contiguous()
        grad_x = grad_w = None
        if ctx.needs_input_grad[0]:
            try:
                grad_x = _nnpack_conv3x3(grad, weight.transpose(0, 1).flip(2, 3))
            except RuntimeError:  # a shape NNPACK refuses: the direct input gradient
                grad_x = _direct_grads(grad, x, weight, [True, False])[0]
        if ctx.needs_input_grad[1]:
            grad_w = _direct_grads(grad, x, weight, [False, True])[1]
        return grad_x, grad_w


class WinogradConv2d(nn.Conv2d):
    """An ``nn.Conv2d`` (same parameters and state_dict) whose training forward runs through Winograd."""

    def forward(self, x):
        if self.training and torch.is_grad_enabled() and x.device.type == "cpu" and x.dtype == torch.float32:
            try:
                return _Winograd3x3.apply(x, self.weight)
            except RuntimeError:  # NNPACK refuses a shape (it reports no reason): the direct conv computes it
                pass
        return super().forward(x)


class _RowDepthwise(torch.autograd.Function):
    """Depthwise 1 x k conv, stride 1; weight gradient through the transposed (k x 1) problem."""

    @staticmethod
    def forward(ctx, x, weight, padding):
        ctx.save_for_backward(x, weight)
        ctx.padding = padding
        return torch.conv2d(x, weight, None, 1, padding, 1, weight.shape[0])

    @staticmethod
    def backward(ctx, grad):
        x, weight = ctx.saved_tensors
        (ph, pw), c = ctx.padding, weight.shape[0]
        grad = grad.contiguous()
        grad_x = grad_w = None
        if ctx.needs_input_grad[0]:
            grad_x = torch.ops.aten.convolution_backward(
                grad, x, weight, None, [1, 1], [ph, pw], [1, 1], False, [0, 0], c, [True, False, False])[0]
        if ctx.needs_input_grad[1]:
            grad_t, x_t = grad.transpose(2, 3).contiguous(), x.transpose(2, 3).contiguous()
            grad_w = torch.ops.aten.convolution_backward(
                grad_t, x_t, weight.transpose(2, 3), None, [1, 1], [pw, ph], [1, 1], False, [0, 0], c,
                [False, True, False])[1].transpose(2, 3)
        return grad_x, grad_w, None


class RowDepthwiseConv2d(RowViewConv2d):
    """An ``nn.Conv2d`` (1 x k depthwise) whose training backward takes oneDNN's fast k x 1 path: through the
    rows' view on channels-last maps (as every run), through transposed copies on NCHW ones."""

    def forward(self, x):
        if self.training and torch.is_grad_enabled() and x.device.type == "cpu" and not takes_row_view(self, x):
            return _RowDepthwise.apply(x, self.weight, self.padding)
        return super().forward(x)  # the rows' view on channels-last maps, else the plain conv


def row_depthwise_eligible(conv: nn.Module) -> bool:
    """A row depthwise conv (``gnv2.train.row_view.is_row_depthwise``) on the CPU."""
    return is_row_depthwise(conv) and conv.weight.device.type == "cpu"


def winograd_eligible(conv: nn.Module) -> bool:
    """3x3, stride 1, padding 1, no dilation, no groups, no bias, zero padding, float32 on the CPU."""
    return (isinstance(conv, nn.Conv2d) and conv.kernel_size == (3, 3) and conv.stride == (1, 1)
            and conv.padding == (1, 1) and conv.dilation == (1, 1) and conv.groups == 1
            and conv.bias is None and conv.padding_mode == "zeros"
            and conv.weight.device.type == "cpu" and conv.weight.dtype == torch.float32)


FAST_KERNELS = {"winograd": (WinogradConv2d, winograd_eligible),
                "row_depthwise": (RowDepthwiseConv2d, row_depthwise_eligible)}


def use_train_kernels(model: nn.Module, winograd: bool = True, row_depthwise: bool = True) -> dict:
    """Switch the eligible convs of ``model`` to the fast training kernels in place; {kernel: count}.

    Only the class of each conv changes, so parameters, optimizer state, state_dict keys and hooks are
    untouched; call it before wrapping the model in DDP. Winograd is skipped where NNPACK is missing.
    """
    wanted = {"winograd": winograd and winograd_available(), "row_depthwise": row_depthwise}
    counts = dict.fromkeys(FAST_KERNELS, 0)
    for module in model.modules():
        if type(module) is not nn.Conv2d:
            continue
        for name, (cls, eligible) in FAST_KERNELS.items():
            if wanted[name] and eligible(module):
                module.__class__ = cls
                counts[name] += 1
                break
    return counts


def use_direct_kernels(model: nn.Module) -> int:
    """Undo ``use_train_kernels`` (and ``use_row_view``): every fast conv becomes a plain ``nn.Conv2d`` again;
    returns how many."""
    fast = tuple(cls for cls, _ in FAST_KERNELS.values()) + (RowViewConv2d,)
    n = 0
    for module in model.modules():
        if type(module) in fast:
            module.__class__ = nn.Conv2d
            n += 1
    return n
