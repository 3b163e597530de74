"""Where a training step's time goes: backbone / neck / head, forward and backward, in ms per GFLOP.

The step is run stage by stage with every tensor crossing a stage boundary detached into a leaf, so each
stage's forward and backward are timed alone: backward runs head -> neck -> backbone, each stage fed the
gradients its leaves collected from the next one (the head's own output gradient is a fixed random tensor).
GFLOPs are torch.utils.flop_counter's forward count per stage; backward is taken as 2x forward (input and
weight gradients): the counter's own backward count treats grouped convs as dense.
``--ops N`` adds torch.profiler's table of the N operators that take most of a whole step's time.

    python benchmarks/stage_profile_train.py --models yolov8s gnv2 --batch 8 --imgsz 320
    python benchmarks/stage_profile_train.py --models gnv2 --ops 15 --bf16
    python benchmarks/stage_profile_train.py --channels-last --stock-batchnorm   # before the wide-view BatchNorm
    python benchmarks/stage_profile_train.py --channels-last --stock-row-conv    # before the 1xk convs as kx1 views
"""

import argparse
import contextlib
import statistics
import time

import torch
from torch.utils.flop_counter import FlopCounterMode

STAGES = ("backbone", "neck", "head")


def stage_of(model, layer):
    if layer is model.head:
        return "head"
    return "backbone" if layer.i < len(model.yaml["backbone"]) else "neck"


def cut(t, exits):
    """``t`` with every float tensor in it replaced by a leaf copy; (original, leaf) pairs go to ``exits``."""
    if isinstance(t, (list, tuple)):
        return type(t)(cut(v, exits) for v in t)
    if isinstance(t, torch.Tensor) and t.requires_grad:
        leaf = t.detach().requires_grad_(True)
        exits.append((t, leaf))
        return leaf
    return t


def staged_step(model, images, clock, flops=None):
    """One forward + backward, stage by stage; fills clock[(stage, 'fwd'|'bwd')] (seconds) and ``flops``."""
    exits = {s: [] for s in STAGES}  # per stage: (its output, the next stages' leaf of it)
    outputs, x = [], images
    for s in STAGES:
        counter = FlopCounterMode(display=False) if flops is not None else contextlib.nullcontext()
        t = time.perf_counter()
        with counter:
            for m in [m for m in model.layers if stage_of(model, m) == s]:
                if m.f != -1:
                    x = outputs[m.f] if isinstance(m.f, int) else [x if j == -1 else outputs[j] for j in m.f]
                x = m(x)
                outputs.append(x)
        clock[(s, "fwd")] = time.perf_counter() - t
        if flops is not None:
            flops[(s, "fwd")] = counter.get_total_flops() / 1e9
        if s != "head":
            pairs = exits[s]
            outputs = [cut(o, pairs) for o in outputs]
            x = outputs[-1]
    gen = torch.Generator().manual_seed(0)
    pending = {"head": [(o, torch.randn(o.shape, generator=gen).to(o.dtype) * 1e-3) for o in x]}
    for s in ("neck", "backbone"):
        pending[s] = exits[s]
    for s in STAGES[::-1]:
        pairs = [(o, g if s == "head" else g.grad) for o, g in pending[s]]
        pairs = [(o, g) for o, g in pairs if g is not None and o.grad_fn is not None]
        t = time.perf_counter()
        torch.autograd.backward([o for o, _ in pairs], [g for _, g in pairs])
        clock[(s, "bwd")] = time.perf_counter() - t
        if flops is not None:
            flops[(s, "bwd")] = 2 * flops[(s, "fwd")]


def print_ops(model, images, autocast, n):
    from torch.profiler import ProfilerActivity, profile

    with profile(activities=[ProfilerActivity.CPU]) as prof:
        with autocast():
            out = model(images)
        sum((o.float() ** 2).mean() for o in out).backward()
    print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=n))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--models", nargs="+", default=["yolov8s", "gnv2"])
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--imgsz", type=int, default=320)
    ap.add_argument("--steps", type=int, default=3)
    ap.add_argument("--bf16", action="store_true", help="run under torch.autocast('cpu', bfloat16)")
    ap.add_argument("--channels-last", action="store_true")
    ap.add_argument("--stock-batchnorm", action="store_true",
                    help="PyTorch's own BatchNorm kernels, not gnv2 train's wide view (gnv2.train.wide_batchnorm)")
    ap.add_argument("--stock-row-conv", action="store_true",
                    help="PyTorch's own 1xk depthwise path, not gnv2 train's kx1 of a view (gnv2.train.row_view)")
    ap.add_argument("--ops", type=int, default=0, help="also print the N most expensive operators of one step")
    a = ap.parse_args()
    from gnv2.models import build_model
    from gnv2.train import keep_freed_memory
    from gnv2.train.amp import prepare
    from gnv2.train.kernel_choice import use_layout_views
    from gnv2.utils.defaults import load_defaults

    keep_freed_memory()
    autocast = (lambda: torch.autocast("cpu", dtype=torch.bfloat16)) if a.bf16 else contextlib.nullcontext
    images = torch.rand(a.batch, 3, a.imgsz, a.imgsz, generator=torch.Generator().manual_seed(0))
    if a.channels_last:
        images = images.contiguous(memory_format=torch.channels_last)
    print(f"batch {a.batch}, imgsz {a.imgsz}, {'bf16 autocast' if a.bf16 else 'fp32'}, "
          f"{torch.get_num_threads()} threads; median of {a.steps} steps after 1 warm-up")
    print(f"{'model':>8} {'stage':>9} {'fwd GF':>7} {'bwd GF':>7} {'fwd ms':>8} {'bwd ms':>8} "
          f"{'fwd ms/GF':>9} {'bwd ms/GF':>9}")
    for name in a.models:
        torch.manual_seed(0)
        model = build_model(name, nc=2).train()
        use_layout_views(model, wide_batchnorm=not a.stock_batchnorm, row_view=not a.stock_row_conv)  # as gnv2 train
        prepare(model, "bf16" if a.bf16 else "fp32", load_defaults()["bf16_norm"])  # as gnv2 train does
        if a.channels_last:
            model = model.to(memory_format=torch.channels_last)
        flops, runs = {}, []
        for k in range(a.steps + 1):
            clock = {}
            with autocast():
                staged_step(model, images, clock, flops if k == 0 else None)
            if k:
                runs.append(clock)
        med = {key: statistics.median(r[key] for r in runs) for key in runs[0]}
        for s in STAGES + ("total",):
            pick = STAGES if s == "total" else (s,)
            ff, bb = (sum(med[(x, d)] for x in pick) * 1e3 for d in ("fwd", "bwd"))
            gf, gb = (sum(flops[(x, d)] for x in pick) for d in ("fwd", "bwd"))
            print(f"{name:>8} {s:>9} {gf:7.2f} {gb:7.2f} {ff:8.1f} {bb:8.1f} {ff / gf:9.2f} {bb / gb:9.2f}",
                  flush=True)
        if a.ops:
            print_ops(model, images, autocast, a.ops)


if __name__ == "__main__":
    main()
