"""`gnv2 bench --models M1,M2 --formats torch,onnx,onnx-int8`: latency side by side, table + JSON."""

import json


def add_arguments(p):
    p.add_argument("--models", required=True, help="comma-separated zoo names (random weights) or weights paths")
    p.add_argument("--formats", default="torch,onnx,onnx-int8", help="torch, onnx, onnx-fp16, onnx-int8")
    p.add_argument("--imgsz", type=int, default=640, help="square input size (default 640)")
    p.add_argument("--threads", type=int, default=None, help="CPU threads (default: all cores)")
    p.add_argument("--runs", type=int, default=50, help="timed frames per runner (default 50)")
    p.add_argument("--warmup", type=int, default=5, help="untimed warm-up frames per runner (default 5)")
    p.add_argument("--calib", type=int, default=32, help="INT8 calibration frames (default 32)")
    p.add_argument("--data", default=None, help="data YAML for INT8 calibration (default coco256 or synthetic)")
    p.add_argument("--profile", action="store_true", help="onnxruntime per-op-type time shares for ONNX runners")
    p.add_argument("--json", default=None, help="also write the rows to this JSON file")


def run(args):
    from gnv2.export.bench import bench, format_profile, format_table
    from gnv2.utils.checks import check_count, check_imgsz
    from gnv2.utils.errors import UserError
    from gnv2.utils.fileio import atomic_write_text

    models = [m.strip() for m in args.models.split(",") if m.strip()]
    formats = [f.strip() for f in args.formats.split(",") if f.strip()]
    if not models or not formats:
        raise UserError("--models and --formats need at least one entry each")
    if args.runs < 1 or args.warmup < 0:
        raise UserError(f"--runs must be >= 1 and --warmup >= 0, got {args.runs} and {args.warmup}")
    check_imgsz(args.imgsz)  # the upper bounds of gnv2.utils.checks
    for name, minimum in (("runs", 1), ("warmup", 0), ("calib", 1)):
        check_count(getattr(args, name), name, minimum)
    rows = bench(models, imgsz=args.imgsz, formats=formats, threads=args.threads, runs=args.runs,
                 warmup=args.warmup, calib=args.calib, data=args.data, profile=args.profile)
    print(format_table(rows))
    if args.profile:
        print(format_profile(rows))
    if args.json:
        atomic_write_text(args.json, json.dumps(rows, indent=1) + "\n")
        print(f"written {args.json}")
    return 0
