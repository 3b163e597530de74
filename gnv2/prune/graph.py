"""One structured pruning pass on Torch-Pruning's dependency graph, and what our modules need for it.

What Torch-Pruning (1.6) handles natively here: Conv/BN/SiLU chains, residual adds (Bottleneck, GhostNetV2
shortcuts are coupled through the add), concatenations (C2f, SPPF, the neck), depthwise convs (SCDown's
stride-2 DWConv, DWConv), upsampling and max-pooling.

What it does not, and what is done instead:
- C2f (and its subclasses C2fGhostV2, C2fCIB): its first conv's output is cut in two by ``split``, and the
  second half feeds both the blocks and the final concat; the graph's index mapping fails on that (an
  IndexError in ``infer_out_channels_recursively``). ``unfold_c2f`` turns cv1 into two convs for the pass
  (``cv1a``, ``cv1b``: the same tensors cut in two) and ``fold_c2f`` joins them back, recording the two
  pruned halves in ``C2f.split`` (a ``widths`` entry of the saved definition, gnv2.models.widths).
- Modules whose forward reshapes by a stored channel count or slices a fixed number of channels
  (YOLOv10's Attention heads and PSA's first conv, GhostConv(V2)'s ``[:, :oup]`` slice, the DFC attention's gate, CBAM's
  channel and spatial gates, ECA/ESE, RFCAConv, MHSA, ADown's halves, timm backbones) are kept whole:
  listed as ignored, so no group that would change their output channels is pruned (their input channels
  may still shrink where a conv reads them). The pruned share of such models is smaller; ``prune`` reports
  the GFLOPs it reached.
- A zoo row holding a group whose importance Torch-Pruning cannot compute (its index mapping through an op it
  mis-traces, e.g. RFCAConv's unfold/reshape) is found by trying each group, kept whole, and the pass re-traced.
- Detect's final class/box convs, the DFL conv and the outputs of YOLOv10's one-to-one copy are never pruned;
  the copy's inner convs read the same neck maps as the one-to-many branch, so they shrink with the neck
  (keeping the copy whole would keep every neck output whole: its depthwise convs couple them).
"""

import copy
import types

import torch
import torch_pruning as tp
from torch import nn

from gnv2.models.block import C2f
from gnv2.models.conv import slice_conv2d
from gnv2.prune.groups import indexed_groups
from gnv2.prune.importance_names import DEFAULT_IMPORTANCE

# modules pruned around, never inside (their forward hard-codes widths Torch-Pruning cannot rewrite)
KEPT_WHOLE = ("Attention", "GhostConv", "GhostConvV2", "DFCAttention", "CBAM", "ChannelAttention",
              "SpatialAttention", "ECA", "ESE", "EffectiveSE", "RFCAConv", "MHSA", "ADown", "TimmBackbone",
              "GhostModuleV2", "SEModule", "SqueezeExcite", "RepVGGDW")
KEPT_OUTPUTS = {"PSA": ("cv1",)}  # convs whose output a forward splits by a stored width (PSA's self.c halves)

IMPORTANCES = {
    "l2": lambda: tp.importance.GroupMagnitudeImportance(p=2),
    "l1": lambda: tp.importance.GroupMagnitudeImportance(p=1),
    "bn": lambda: tp.importance.BNScaleImportance(),
    "random": lambda: tp.importance.RandomImportance(),
}
MAX_RETRACES = 8  # rows found mis-traced and kept whole, one re-trace each
TRACE_IMGSZ = 128  # the dependency graph's example input: shapes only, so small is enough


def _cut_conv(conv_block, start, stop):
    """A copy of a Conv (conv + BN + act) keeping output channels start:stop."""
    part = copy.deepcopy(conv_block)
    part.conv = slice_conv2d(conv_block.conv, slice(start, stop))
    bn = conv_block.bn
    part.bn = nn.BatchNorm2d(stop - start, bn.eps, bn.momentum)
    for key in ("weight", "bias", "running_mean", "running_var"):
        getattr(part.bn, key).data = getattr(bn, key).data[start:stop].clone()
    return part


def _join_convs(a, b):
    """One Conv whose output channels are a's then b's (the inverse of two _cut_conv)."""
    joined = copy.deepcopy(a)
    joined.conv = nn.Conv2d(a.conv.in_channels, a.conv.out_channels + b.conv.out_channels, a.conv.kernel_size,
                            a.conv.stride, a.conv.padding, a.conv.dilation, a.conv.groups, False)
    joined.conv.weight.data = torch.cat((a.conv.weight.data, b.conv.weight.data))
    joined.bn = nn.BatchNorm2d(joined.conv.out_channels, a.bn.eps, a.bn.momentum)
    for key in ("weight", "bias", "running_mean", "running_var"):
        getattr(joined.bn, key).data = torch.cat((getattr(a.bn, key).data, getattr(b.bn, key).data))
    return joined


def _two_conv_forward(self, x):
    y = [self.cv1a(x), self.cv1b(x)]
    for m in self.m:
        y.append(m(y[-1]))
    return self.cv2(torch.cat(y, 1))


def unfold_c2f(model):
    """Every C2f's cv1 as two convs (cv1a straight on, cv1b into the blocks), for the graph to trace."""
    for m in model.modules():
        if isinstance(m, C2f) and not hasattr(m, "cv1a"):
            a, total = (m.split or (m.c, m.c))[0], m.cv1.conv.out_channels
            m.cv1a, m.cv1b = _cut_conv(m.cv1, 0, a), _cut_conv(m.cv1, a, total)
            m.cv1 = None
            m.forward = types.MethodType(_two_conv_forward, m)
    return model


def fold_c2f(model):
    """Back to one cv1 per C2f, its pruned halves recorded in ``split``."""
    for m in model.modules():
        if isinstance(m, C2f) and hasattr(m, "cv1a"):
            m.split = [m.cv1a.conv.out_channels, m.cv1b.conv.out_channels]
            m.cv1 = _join_convs(m.cv1a, m.cv1b)
            del m.cv1a, m.cv1b, m.forward  # the class's forward again
    return model


def ignored_layers(model):
    """Modules whose output channels stay: the head's outputs, the DFL, YOLOv10's copy, KEPT_WHOLE modules."""
    head = model.head
    ignored = [head.dfl] + [branch[-1] for branch in (*head.cv2, *head.cv3)]
    for attr in ("one2one_cv2", "one2one_cv3"):  # YOLOv10's copy: its outputs; inside it follows the neck's widths
        ignored += [branch[-1] for branch in getattr(head, attr, None) or ()]
    ignored += [m for m in model.modules() if type(m).__name__ in KEPT_WHOLE]
    ignored += [getattr(m, a) for m in model.modules() for a in KEPT_OUTPUTS.get(type(m).__name__, ())]
    return ignored


def head_sum(output):
    """A scalar from the raw head output (train mode; both YOLOv10 branches), for the graph's trace."""
    maps = [*output["one2many"], *output["one2one"]] if isinstance(output, dict) else output
    return sum(t.sum() for t in maps)


def _both_branches(self, x):
    """YOLOv10's training output without the one-to-one branch's detach, so the graph sees what it reads. Not
    the head's own undetached forward (``o2o_detach`` false): that runs the one-to-one branch first, and traced
    in that order Torch-Pruning left a YOLOv10n neck conv unpruned against its pruned input."""
    return {"one2many": self.forward_maps(x, self.cv2, self.cv3),
            "one2one": self.forward_maps(x, self.one2one_cv2, self.one2one_cv3)}


def trace_heads(model, on):
    """Switch a YOLOv10 head's tracing forward on (``on``) or back to its class's forward."""
    head = model.head
    if getattr(head, "one2one_cv2", None) is not None:
        if on:
            head.forward = types.MethodType(_both_branches, head)
        elif "forward" in vars(head):
            del head.forward


def mis_traced_rows(pruner, model):
    """The zoo rows (``model.layers[i]``) holding a group whose importance Torch-Pruning cannot compute."""
    row_of = {id(m): row for row in model.layers for m in row.modules()}
    failing = []
    for group in pruner.DG.get_all_groups(ignored_layers=pruner.ignored_layers,
                                          root_module_types=pruner.root_module_types):
        try:
            pruner.importance(group)
        except (IndexError, RuntimeError):
            row = row_of.get(id(group[0].dep.target.module))
            if row is not None and row not in failing:
                failing.append(row)
    return failing


def prune_to(model, target_gflops, gflops_of, importance=DEFAULT_IMPORTANCE, imgsz=None, round_to=8, max_ratio=0.9,
             steps=20):
    """Prune ``model`` in place (train mode) until ``gflops_of(model) <= target_gflops`` or ``max_ratio`` of
    every prunable group is gone; returns the GFLOPs reached. Widths are kept multiples of ``round_to``."""
    model.train()
    unfold_c2f(model)
    trace_heads(model, True)
    try:
        with indexed_groups():  # the same groups, found without 1.6's quadratic scans
            size = TRACE_IMGSZ if imgsz is None else imgsz
            example = torch.zeros(1, 3, size, size)
            kept = []  # zoo rows whose groups Torch-Pruning mis-traces: kept whole, and the pass goes on without them
            reached = gflops_of(model)
            for _ in range(MAX_RETRACES):
                pruner = tp.pruner.MetaPruner(model, example, importance=IMPORTANCES[importance](),
                                              pruning_ratio=max_ratio, iterative_steps=steps, round_to=round_to,
                                              ignored_layers=ignored_layers(model) + kept, output_transform=head_sum)
                try:
                    for _ in range(steps):
                        if reached <= target_gflops:
                            break
                        pruner.step()
                        reached = gflops_of(model)
                    break
                except (IndexError, RuntimeError):
                    failing = mis_traced_rows(pruner, model)
                    if not failing or len(kept) + len(failing) > MAX_RETRACES:
                        raise
                    kept += failing
                    reached = gflops_of(model)
    finally:
        trace_heads(model, False)
        fold_c2f(model)
    return reached
