"""`gnv2 ablate --grid G --data D ...` runs a grid (or this process's shard of it) and writes its report;
`gnv2 ablate report DIR... --out DIR` merges the folders of several shards into one report."""

import sys


def add_arguments(p):
    p.add_argument("--grid", help="grid YAML, or a shipped grid by name from any folder (paper, table3 ... table6, demo)")
    p.add_argument("--data", help="data.yaml to train and validate on (not needed with --profile-only)")
    p.add_argument("--out", help="results folder, shared by reruns and shards (default runs/ablate/<grid>)")
    p.add_argument("--epochs", type=int, help="override every row's epochs")
    p.add_argument("--imgsz", type=int, help="override every row's image size (multiple of 32)")
    p.add_argument("--batch", type=int, help="override every row's batch size")
    p.add_argument("--workers", type=int, help="override every row's dataloader workers")
    p.add_argument("--device", help="cpu, cuda:0, ... (default: the train default)")
    p.add_argument("--shard", metavar="i/N", help="i/N: take every N-th row starting at the i-th (1-based); default: the "
                                   "Slurm array task when SLURM_ARRAY_TASK_ID is set, else all rows")
    p.add_argument("--seeds", type=int, default=1, help="train each row K times (seed, seed+1, ...): mean ± std")
    p.add_argument("--profile-only", action="store_true", help="only params / GFLOPs / size, no training")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="any train setting for every row (repeatable), e.g. --set optimizer=AdamW --set lr0=0.002")
    p.add_argument("--list", action="store_true", help="print this shard's row ids, models and status; run nothing")
    add_latency_arguments(p)
    sub = p.add_subparsers(dest="action")
    rep = sub.add_parser("report", help="merge result folders (e.g. shards) into one report",
                         description="merge result folders (e.g. shards) into one report")
    rep.add_argument("dirs", nargs="+", help="folders written by gnv2 ablate --out")
    rep.add_argument("--out", dest="report_out", metavar="DIR", required=True, help="where the merged report goes")
    add_latency_arguments(rep)


def add_latency_arguments(p):
    """The latency columns' flags, shared by gnv2 ablate, gnv2 ablate report and gnv2 profile."""
    p.add_argument("--no-latency", action="store_true",
                   help="skip the CPU latency columns (ONNX Runtime FP32, batch 1, all cores) and their timing")
    p.add_argument("--int8", action="store_true", help="also time each row's onnx-int8 export")
    p.add_argument("--latency-rounds", type=int, default=20, metavar="N",
                   help="interleaved timing rounds, every row once per round (default 20)")


def check_latency_arguments(args):
    from gnv2.utils.errors import UserError

    if args.latency_rounds < 1:
        raise UserError(f"--latency-rounds must be >= 1, got {args.latency_rounds}")


def run(args):
    from gnv2.utils.errors import UserError

    check_latency_arguments(args)
    if args.action == "report":
        from gnv2.ablate import write_report

        if not args.no_latency:  # the merged rows timed together here, not the shards' own numbers
            from gnv2.ablate.latency import measure_latency

            measure_latency(args.dirs, args.report_out, int8=args.int8, rounds=args.latency_rounds,
                            log=lambda msg: print(msg, file=sys.stderr, flush=True))
        written = write_report(args.dirs, args.report_out)
        print(f"report: {written['report']}")
        return 0
    if not args.grid:
        raise UserError("--grid GRID.yaml is required (or the 'report' sub-command)")
    from gnv2.ablate.api import ablate, parse_sets

    result = ablate(args.grid, data=args.data, out=args.out, epochs=args.epochs, imgsz=args.imgsz,
                    device=args.device, batch=args.batch, workers=args.workers, shard=args.shard,
                    seeds=args.seeds, profile_only=args.profile_only, settings=parse_sets(args.set),
                    list_only=args.list, latency=not args.no_latency, int8=args.int8,
                    latency_rounds=args.latency_rounds, log=lambda msg: print(msg, file=sys.stderr, flush=True))
    if args.list:
        for spec in result["runs"]:
            tables = ", ".join(f"{t}/{label}" for t, label in spec.members)
            print(f"{spec.run_id}\t{spec.model}\t{result['status'][spec.run_id]}\t{tables}")
        return 0
    counts = {}
    for outcome in result["outcomes"].values():
        counts[outcome] = counts.get(outcome, 0) + 1
    print(", ".join(f"{n} {k}" for k, n in sorted(counts.items())) or "no rows in this shard")
    print(f"report: {result['report']}")
    return 1 if counts.get("failed") else 0
