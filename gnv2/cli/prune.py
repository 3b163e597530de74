"""`gnv2 prune --weights best.pt --data D --gflops 0.6`: structured pruning (Torch-Pruning) with a distilled
fine-tune after each step; the work is gnv2.prune.prune()."""


def add_arguments(p):
    from gnv2.prune.importance_names import DEFAULT_IMPORTANCE, IMPORTANCE_NAMES

    p.add_argument("--weights", required=True, help="the gnv2 .pt to prune (trained weights)")
    p.add_argument("--data", default=None,
                   help="data.yaml to fine-tune on after each step (not needed with --epochs 0)")
    p.add_argument("--gflops", type=float, default=0.6, help="target: this ratio of the model's GFLOPs (default 0.6)")
    p.add_argument("--steps", type=int, default=2, help="pruning steps, each with its fine-tune (default 2)")
    p.add_argument("--epochs", type=int, default=1, help="fine-tune epochs after each step (default 1; 0: none)")
    p.add_argument("--importance", default=DEFAULT_IMPORTANCE, choices=sorted(IMPORTANCE_NAMES),
                   help=f"channel importance (default {DEFAULT_IMPORTANCE}: L2 norm of each coupled group)")
    p.add_argument("--teacher", default="parent",
                   help="teacher of the fine-tunes: parent (the unpruned weights, default), a .pt, or none")
    p.add_argument("--imgsz", type=int, default=None, help="fine-tune size (default: the weights' trained size)")
    p.add_argument("--batch", type=int, default=None, help="fine-tune batch (default: train's)")
    p.add_argument("--device", default=None, help="fine-tune device (default: train's)")
    p.add_argument("--workers", type=int, default=None, help="fine-tune dataloader workers (default: train's)")
    p.add_argument("--no-latency", dest="latency", action="store_false",
                   help="skip the ONNX latency of parent and result at the end")
    p.add_argument("--out", default="runs/prune", help="folder of prune runs (default runs/prune)")
    p.add_argument("--name", default="exp", help="run folder name (default exp)")


def run(args):
    import json
    import os

    from gnv2.prune import prune

    teacher = None if str(args.teacher).lower() in ("none", "null", "") else args.teacher
    overrides = {k: getattr(args, k) for k in ("imgsz", "batch", "device", "workers") if getattr(args, k) is not None}
    folder = prune(args.weights, args.data, gflops=args.gflops, steps=args.steps, epochs=args.epochs,
                   importance=args.importance, teacher=teacher, out=args.out, name=args.name, latency=args.latency,
                   **overrides)
    if int(os.environ.get("RANK", 0)) != 0:  # under torchrun rank 0 reports
        return 0
    record = json.loads((folder / "prune.json").read_text())
    before, after = record["before"], record["after"]
    print(f"pruned: {after['gflops']} GFLOPs ({after['gflops'] / before['gflops']:.2f}x), {after['params']:,} params "
          f"({after['params'] / before['params']:.2f}x)")
    for key, timing in (record.get("latency") or {}).items():
        onnx = timing.get("onnx") or {}
        print(f"  {key}: " + (f"{onnx['median_ms']:.1f} ms (onnx)" if "median_ms" in onnx else str(timing)))
    print(f"prune folder: {folder} (pruned.pt, prune.json)")
    return 0
