"""Images per second of one full training step (fixed batch: forward, loss, backward, optimizer, EMA).

Also the share of the step spent in the task-aligned assigner and in the whole loss (assigner included),
so that where the time goes is visible next to the throughput. Data loading is excluded. Each model and
size is timed with both conv kernel sets side by side (``direct``: oneDNN for every conv; ``fast``: what
``gnv2 train`` uses on CPU: 3x3 stride-1 convs through NNPACK's Winograd, 1xk depthwise weight gradients
through the transposed problem; see gnv2/train/train_kernels.py), and the ``floor`` column is the step
time if the whole step were 3x the model's forward GFLOPs (thop; convs are nearly all of them: forward,
input gradient, weight gradient) computed at this machine's measured sgemm peak with nothing else.

    python benchmarks/train_step.py                       # yolov8s and gnv2, batch 8, imgsz 320 and 640
    python benchmarks/train_step.py --models yolov8n --sizes 160 --steps 5
"""

import argparse
import os
import time

os.environ.setdefault("GOMP_SPINCOUNT", "10000")  # as gnv2 train does, before torch loads (see train_kernels.py)

import torch  # noqa: E402

from gnv2.models import build_model  # noqa: E402
from gnv2.models.profile import profile_model  # noqa: E402
from gnv2.train.train_kernels import use_train_kernels, winograd_available  # noqa: E402
from gnv2.train import loss as loss_module  # noqa: E402
from gnv2.train.ema import ModelEMA  # noqa: E402
from gnv2.train.loss import build_loss  # noqa: E402
from gnv2.train.optim import build_optimizer  # noqa: E402
from gnv2.utils.errors import UserError  # noqa: E402

REFERENCE_S_PER_STEP = {("yolov8s", 320): 2.7}  # reference YOLOv8 implementation, 2 cores, batch 8


class Timer:
    """Accumulates wall time of a wrapped function."""

    def __init__(self, fn):
        self.fn, self.seconds = fn, 0.0

    def __call__(self, *a, **k):
        t = time.perf_counter()
        out = self.fn(*a, **k)
        self.seconds += time.perf_counter() - t
        return out


def fixed_batch(batch, imgsz, nc, boxes_per_image=6, seed=0):
    g = torch.Generator().manual_seed(seed)
    images = torch.rand(batch, 3, imgsz, imgsz, generator=g)
    n = batch * boxes_per_image
    xy = torch.rand(n, 2, generator=g) * imgsz * 0.7
    wh = torch.rand(n, 2, generator=g) * imgsz * 0.3 + 8
    targets = torch.cat([torch.arange(batch).repeat_interleave(boxes_per_image)[:, None].float(),
                         torch.randint(0, nc, (n, 1), generator=g).float(), xy, (xy + wh).clamp(max=imgsz)], 1)
    return images, targets


def sgemm_peak_gflops(n=2048, runs=10):
    """Achieved GFLOPS of a large float32 matrix product: what a compute-bound conv can reach here."""
    a, b = torch.randn(n, n), torch.randn(n, n)
    for _ in range(3):
        a @ b
    t = time.perf_counter()
    for _ in range(runs):
        a @ b
    return 2 * n**3 * runs / (time.perf_counter() - t) / 1e9


def bench(name, batch, imgsz, steps, warmup, nc=2, channels_last=False, kernel="direct"):
    torch.manual_seed(0)
    model = build_model(name, nc=nc).train()
    if kernel == "fast":
        use_train_kernels(model)
    loss_fn = build_loss(model, {})
    optimizer = build_optimizer(model, "SGD", lr=0.01, momentum=0.937, weight_decay=5e-4)
    ema = ModelEMA(model)
    images, targets = fixed_batch(batch, imgsz, nc)
    if channels_last:
        model = model.to(memory_format=torch.channels_last)
        images = images.contiguous(memory_format=torch.channels_last)
    assign = Timer(loss_module.task_aligned_assign)
    loss_module.task_aligned_assign = assign
    t_loss = t_opt = 0.0
    try:
        for k in range(warmup + steps):
            if k == warmup:
                assign.seconds, t_loss, t_opt = 0.0, 0.0, 0.0
                start, cpu_start = time.perf_counter(), time.process_time()
            preds = model(images)
            t = time.perf_counter()
            loss, _ = loss_fn(preds, targets)
            t_loss += time.perf_counter() - t
            loss.backward()
            t = time.perf_counter()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 10.0, foreach=True)
            optimizer.step()
            optimizer.zero_grad(set_to_none=True)
            ema.update(model)
            t_opt += time.perf_counter() - t
        total = time.perf_counter() - start
        cpu = time.process_time() - cpu_start
    finally:
        loss_module.task_aligned_assign = assign.fn
    per_step = total / steps
    return dict(model=name, imgsz=imgsz, batch=batch, s_per_step=per_step, img_per_s=batch / per_step,
                cpu_s_per_step=cpu / steps,
                assigner=assign.seconds / total, loss=t_loss / total, optim_ema=t_opt / total)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--models", nargs="+", default=["yolov8s", "gnv2"])
    ap.add_argument("--sizes", nargs="+", type=int, default=[320, 640])
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--steps", type=int, default=5)
    ap.add_argument("--warmup", type=int, default=2)
    ap.add_argument("--channels-last", action="store_true", help="NHWC model and batch (CPU experiment)")
    ap.add_argument("--kernels", nargs="+", default=["direct", "fast"], choices=["direct", "fast"])
    args = ap.parse_args()
    peak = sgemm_peak_gflops()
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, batch {args.batch}, "
          f"GOMP_SPINCOUNT={os.environ.get('GOMP_SPINCOUNT')}, NNPACK {winograd_available()}, "
          f"sgemm peak {peak:.1f} GFLOPS")
    print("s/step is wall time; cpu-s is process CPU time per step (less sensitive to a shared machine)")
    print(f"{'model':>10} {'imgsz':>5} {'kernel':>8} {'s/step':>7} {'cpu-s':>6} {'img/s':>6} {'assigner':>8} "
          f"{'loss':>6} {'opt+ema':>7} {'floor':>6}  vs ref")
    for name in args.models:
        for size in args.sizes:
            try:
                floor = 3 * profile_model(name, imgsz=size)["gflops"] * args.batch / peak
                for kernel in args.kernels:
                    r = bench(name, args.batch, size, args.steps, args.warmup, channels_last=args.channels_last,
                              kernel=kernel)
                    ref = REFERENCE_S_PER_STEP.get((name, size)) if args.batch == 8 else None
                    speedup = f"{ref / r['s_per_step']:.2f}x" if ref else "-"
                    print(f"{name:>10} {size:>5} {kernel:>8} {r['s_per_step']:7.3f} {r['cpu_s_per_step']:6.2f} "
                          f"{r['img_per_s']:6.2f} {r['assigner']:8.1%} {r['loss']:6.1%} {r['optim_ema']:7.1%} "
                          f"{floor:6.2f}  {speedup}", flush=True)
            except UserError as e:
                print(f"{name:>10} skipped: {e}")
                break


if __name__ == "__main__":
    main()
