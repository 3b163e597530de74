"""Seconds per training step, gnv2 beside the reference YOLOv8 implementation, measured in one run here.

One step on a fixed batch: forward, loss (task-aligned assignment + CIoU + DFL), backward, gradient clip
10, SGD step, EMA update; data loading excluded. gnv2's step runs as `gnv2 train` runs it: a channels-last
batch (``channels_last: true``) and, per ``--precisions``, FP32 or BF16 autocast (what ``amp: true`` takes on a
CPU with native BF16; bf16 is skipped, with a line saying so, on a CPU without it). The reference trains in
FP32 on the CPU (its AMP is CUDA-only), so it is timed once per round. Each measurement is a fresh process (gnv2's as `gnv2 train`
starts: short OpenMP spin, freed memory kept for reuse, the conv kernels --conv-kernel names; the reference's through
../shared/bench/reference.sh, as its users run it), and the two alternate over ``--rounds`` rounds so that
machine noise hits both alike. The ratio is the reference's median s/step over gnv2's (above 1: gnv2 is
faster); then GNV2's s/step over YOLOv8s' per precision (below 1: GNV2 is cheaper) and each model's BF16
gain (FP32 s/step over BF16 s/step). Without --reference only gnv2 is timed and no reference ratio is printed.

    python benchmarks/train_step.py --reference ../shared/bench/reference.sh        # yolov8s and gnv2, b8 @ 320
    python benchmarks/train_step.py --models yolov8n --imgsz 160 --rounds 3
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

REFERENCE_MODELS = {"yolov8n", "yolov8s", "yolov8m", "yolov10n", "yolov10s"}  # same names in both zoos


def cpu_model() -> str:
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return "unknown CPU"


def fixed_batch(batch, imgsz, nc, boxes_per_image=6, seed=0):
    """The reference benchmark's batch (same generator draws), as gnv2's targets [image, class, x1y1x2y2 px]."""
    import torch

    g = torch.Generator().manual_seed(seed)
    images = torch.rand(batch, 3, imgsz, imgsz, generator=g)
    n = batch * boxes_per_image
    xy = torch.rand(n, 2, generator=g) * 0.7
    wh = torch.rand(n, 2, generator=g) * 0.3 + 8 / imgsz
    x2y2 = (xy + wh).clamp(max=1.0)
    classes = torch.randint(0, nc, (n, 1), generator=g).float()
    index = torch.arange(batch).repeat_interleave(boxes_per_image)[:, None].float()
    return images, torch.cat([index, classes, xy * imgsz, x2y2 * imgsz], 1)


def worker(a):
    """One gnv2 measurement in this (fresh) process; prints one JSON line."""
    from gnv2.train import keep_freed_memory, shorten_openmp_spin

    shorten_openmp_spin()  # as gnv2 train does: before torch loads ...
    keep_freed_memory()  # ... and before the first step
    import torch

    from gnv2.models import build_model
    from gnv2.train.amp import GroupedConvFP32, autocast, float_predictions, prepare
    from gnv2.train.ema import ModelEMA
    from gnv2.train.kernel_choice import apply_kernels, kernel_set, use_layout_views
    from gnv2.train.loss import build_loss
    from gnv2.train.optim import build_optimizer
    from gnv2.utils.defaults import load_defaults

    torch.manual_seed(0)
    model = build_model(a.model, nc=a.nc).train()
    loss_fn = build_loss(model, load_defaults())
    images, targets = fixed_batch(a.batch, a.imgsz, a.nc)
    if a.channels_last:
        images = images.contiguous(memory_format=torch.channels_last)
    choice = kernel_set(a.conv_kernel, "cpu")
    apply_kernels(model, choice)
    use_layout_views(model, wide_batchnorm=not a.stock_batchnorm, row_view=not a.stock_row_conv)  # as gnv2 train
    precision, _, norm = a.precision.partition("-")  # 'bf16-fp32norm': bf16_norm: fp32 (BatchNorm in FP32)
    prepare(model, precision, "fp32" if norm == "fp32norm" else load_defaults()["bf16_norm"])  # as gnv2 train
    if a.stock_row_conv and precision == "bf16":  # before gnv2.train.row_view: every grouped conv in FP32 under BF16
        for m in model.modules():
            if type(m) is torch.nn.Conv2d and m.groups > 1:
                m.__class__ = GroupedConvFP32
    optimizer = build_optimizer(model, "SGD", lr=0.01, momentum=0.937, weight_decay=5e-4)
    ema = ModelEMA(model)
    times = []
    for k in range(a.warmup + a.steps):
        t = time.perf_counter()
        with autocast(precision, "cpu"):
            preds = model(images)
        loss, _ = loss_fn(float_predictions(preds), targets)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 10.0, foreach=True)
        optimizer.step()
        optimizer.zero_grad(set_to_none=True)
        ema.update(model)
        if k >= a.warmup:
            times.append(time.perf_counter() - t)
    print(json.dumps({"impl": "gnv2", "model": a.model, "s_per_step": statistics.median(times),
                      "conv_kernel": choice, "precision": a.precision, "threads": torch.get_num_threads()}))


def has_native_bf16() -> bool:
    from gnv2.utils.cpu import has_native_bf16 as native

    return native()


def run_json(cmd):
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    return json.loads([line for line in out.splitlines() if line.startswith("{")][-1])


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--reference", help="path to ../shared/bench/reference.sh; without it no ratio is printed")
    ap.add_argument("--models", nargs="+", default=["yolov8s", "gnv2"])
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--imgsz", type=int, default=320)
    ap.add_argument("--nc", type=int, default=2)
    ap.add_argument("--steps", type=int, default=5)
    ap.add_argument("--warmup", type=int, default=2)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--conv-kernel", default="direct", help="gnv2's conv kernels (default: direct, as gnv2 train)")
    ap.add_argument("--precisions", nargs="+", default=["fp32", "bf16"], choices=["fp32", "bf16", "bf16-fp32norm"],
                    help="gnv2's step precisions (bf16 only where the CPU has native BF16; bf16-fp32norm: "
                         "BatchNorm in FP32, as gnv2 train --bf16-norm fp32)")
    ap.add_argument("--channels-last", default=True, action=argparse.BooleanOptionalAction,
                    help="channels-last batch, as gnv2 train's channels_last: true (default on)")
    ap.add_argument("--stock-batchnorm", action="store_true",
                    help="also time each precision with PyTorch's own BatchNorm kernels ('stock-bn' rows: the step "
                         "before gnv2.train.wide_batchnorm), in the same rounds")
    ap.add_argument("--stock-row-conv", action="store_true",
                    help="also time each precision as before gnv2.train.row_view ('stock-row' rows, in the same "
                         "rounds): the 1xk depthwise convs on PyTorch's own path and, under BF16, every grouped conv "
                         "in FP32")
    ap.add_argument("--precision", default="fp32", help=argparse.SUPPRESS)
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--model", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.worker:
        return worker(a)
    common = ["--batch", str(a.batch), "--imgsz", str(a.imgsz), "--nc", str(a.nc), "--steps", str(a.steps),
              "--warmup", str(a.warmup)]
    print(f"CPU: {cpu_model()}, {os.cpu_count()} cores; batch {a.batch}, imgsz {a.imgsz}, {a.steps} timed steps "
          f"after {a.warmup} per process, {a.rounds} interleaved rounds", flush=True)
    precisions = [p for p in a.precisions if p == "fp32" or has_native_bf16()]
    if precisions != a.precisions:
        print("bf16: skipped, this CPU has no native BF16 (amx_bf16 / avx512_bf16 not in its flags)", flush=True)
    layout = ["--channels-last" if a.channels_last else "--no-channels-last"]
    variants = [("", [])] + [(suffix, [flag]) for suffix, flag, on in (
        (" stock-bn", "--stock-batchnorm", a.stock_batchnorm), (" stock-row", "--stock-row-conv", a.stock_row_conv))
        if on]
    seconds = {}
    for r in range(a.rounds):
        for model in a.models:
            jobs = [(f"gnv2 {p}{suffix}",
                     [sys.executable, __file__, "--worker", "--model", model, "--precision", p, "--conv-kernel",
                      a.conv_kernel] + layout + common + flags)
                    for p in precisions for suffix, flags in variants]
            if a.reference and model in REFERENCE_MODELS:
                jobs.append(("reference", ["bash", a.reference, "train-step", "--model", model] + common))
            for impl, cmd in (jobs if r % 2 == 0 else jobs[::-1]):  # alternate who goes first
                res = run_json(cmd)
                seconds.setdefault((model, impl), []).append(res["s_per_step"])
                extra = f" (conv_kernel {res['conv_kernel']})" if impl != "reference" else ""
                print(f"round {r + 1}: {model:>8} {impl:>18} {res['s_per_step']:.3f} s/step{extra}", flush=True)
    med = {key: statistics.median(ts) for key, ts in seconds.items()}
    print(f"\n{'model':>8} {'impl':>18} {'median s/step':>13} {'img/s':>6}  rounds")
    for (model, impl), ts in seconds.items():
        print(f"{model:>8} {impl:>18} {med[(model, impl)]:13.3f} {a.batch / med[(model, impl)]:6.2f}  "
              f"{', '.join(f'{t:.3f}' for t in ts)}")
    print()
    for model in a.models:
        if (model, "reference") in med:
            for p in precisions:
                ratio = med[(model, "reference")] / med[(model, f"gnv2 {p}")]
                print(f"{model}: gnv2 {p} speed = {ratio:.2f}x the reference's FP32 (reference s/step / gnv2 s/step)")
    light, base = "gnv2", "yolov8s"
    if light in a.models and base in a.models:
        for p in precisions:
            ratio = med[(light, f"gnv2 {p}")] / med[(base, f"gnv2 {p}")]
            print(f"{p}: GNV2 step = {ratio:.2f}x gnv2's YOLOv8s step (GNV2 s/step / YOLOv8s s/step; target <= 1.0)")
    for p in (q for q in precisions if q != "fp32" and "fp32" in precisions):
        for model in a.models:
            gain = med[(model, "gnv2 fp32")] / med[(model, f"gnv2 {p}")]
            print(f"{model}: {p.upper()} gain = {gain:.2f}x (FP32 s/step / {p.upper()} s/step; target >= 1.5)")
    what = {" stock-bn": "wide-view BatchNorm = {:.2f}x the step with PyTorch's stock BatchNorm",
            " stock-row": "1xk convs as kx1 of a view (BF16: stride-1 grouped convs in BF16) = {:.2f}x the step "
                          "before them"}
    for (model, impl), t in med.items():
        for suffix, line in what.items():
            if impl.endswith(suffix):
                after = med[(model, impl.removesuffix(suffix))]
                print(f"{model}: {impl.split()[1]} step with gnv2's " + line.format(after / t))
    print(f"CPU: {cpu_model()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
