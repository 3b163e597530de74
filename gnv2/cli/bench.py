"""`gnv2 bench --models yolov8s gnv2 --imgsz 320 640 --formats all [--reference ../shared/bench/reference.sh]`:
latency side by side in interleaved rounds, the fastest format named, table + JSON."""

import json


def add_arguments(p):
    from gnv2.runtime.formats import BENCH_FORMATS
    from gnv2.utils.cpu import PRECISIONS
    from gnv2.utils.defaults import load_deploy_defaults

    size = load_deploy_defaults()["imgsz"]
    p.add_argument("--models", nargs="+", required=True,
                   help="zoo names (random weights) or weights paths, space- or comma-separated")
    p.add_argument("--formats", nargs="+", default=["torch,onnx,onnx-int8"],
                   help=f"{', '.join(BENCH_FORMATS)}, or all (every one whose runtime is installed); "
                        f"default torch,onnx,onnx-int8")
    p.add_argument("--imgsz", type=int, nargs="+", default=[size], help=f"square input sizes (default {size})")
    p.add_argument("--precision", choices=PRECISIONS, default=None,
                   help="force this precision where the runtime offers it (default: each precision the CPU "
                        "computes natively, BF16 only with AMX or AVX-512-BF16)")
    p.add_argument("--reference", default=None, metavar="SCRIPT",
                   help="also time the reference's own ONNX/OpenVINO exports (../shared/bench/reference.sh)")
    p.add_argument("--threads", type=int, default=None, help="CPU threads (default: all cores)")
    p.add_argument("--runs", type=int, default=50, help="timed frames per runner (default 50)")
    p.add_argument("--warmup", type=int, default=5, help="untimed warm-up frames per runner (default 5)")
    p.add_argument("--calib", type=int, default=32, help="INT8 calibration frames (default 32)")
    p.add_argument("--data", default=None, help="data YAML for INT8 calibration (default coco256 or synthetic)")
    p.add_argument("--profile", action="store_true", help="onnxruntime per-op-type time shares for ONNX runners")
    p.add_argument("--json", default=None, help="also write the rows to this JSON file")


def split_list(values):
    return [v.strip() for value in values for v in str(value).split(",") if v.strip()]


def run(args):
    from gnv2.export.bench import bench, format_profile, format_summary, format_table
    from gnv2.utils.checks import check_count, check_imgsz
    from gnv2.utils.cpu import cpu_model
    from gnv2.utils.errors import UserError
    from gnv2.utils.fileio import atomic_write_text

    models, formats = split_list(args.models), split_list(args.formats)
    if not models or not formats:
        raise UserError("--models and --formats need at least one entry each")
    if args.runs < 1 or args.warmup < 0:
        raise UserError(f"--runs must be >= 1 and --warmup >= 0, got {args.runs} and {args.warmup}")
    sizes = [check_imgsz(s) for s in args.imgsz]  # the upper bounds of gnv2.utils.checks
    for name, minimum in (("runs", 1), ("warmup", 0), ("calib", 1)):
        check_count(getattr(args, name), name, minimum)
    rows = bench(models, sizes, formats=formats, threads=args.threads, runs=args.runs, warmup=args.warmup,
                 calib=args.calib, data=args.data, profile=args.profile, precision=args.precision,
                 reference=args.reference)
    print(f"CPU: {cpu_model()}; batch 1; rounds interleaved ({args.runs} timed, {args.warmup} warm-up)")
    print(format_table(rows))
    print(format_summary(rows))
    if args.profile:
        print(format_profile(rows))
    if args.json:
        atomic_write_text(args.json, json.dumps(rows, indent=1) + "\n")
        print(f"written {args.json}")
    return 0
