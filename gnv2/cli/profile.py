"""`gnv2 profile MODEL | --all`: params, GFLOPs, FP16 size, as JSON lines or the paper's tables;
with --all also the CPU latency of every model, timed side by side (ONNX Runtime, batch 1, all cores)."""

import json

from gnv2.ablate.tables import COLUMNS, COMPLEXITY_COLUMNS, LATENCY_KEYS, delta_table, latency_note, latency_values
from gnv2.cli.ablate import add_latency_arguments, check_latency_arguments
from gnv2.utils.errors import UserError

BASELINE = "yolov8s"


def add_arguments(p):
    p.add_argument("model", nargs="?", help="zoo name (yolov8s, gnv2, ...), a model YAML path or a .pt (a pruned one too)")
    p.add_argument("--all", action="store_true", help="every zoo model, as the paper's tables")
    p.add_argument("--nc", type=int, default=None, help="number of classes (default: 80 for one model, 2 for --all)")
    from gnv2.utils.defaults import load_deploy_defaults

    size = load_deploy_defaults()["imgsz"]  # the deploy card's default size
    p.add_argument("--imgsz", type=int, default=size, help=f"square input size, a multiple of 32 (default {size})")
    p.add_argument("--json", action="store_true", help="one JSON object per line")
    add_latency_arguments(p)  # --all only: one model's latency is `gnv2 bench --models MODEL`


def run(args):
    from gnv2.ablate.grid import PAPER_GRID, load_grid
    from gnv2.models import list_models
    from gnv2.models.profile import profile_model
    from gnv2.utils.checks import check_imgsz

    if args.imgsz < 32 or args.imgsz % 32:
        raise UserError(f"--imgsz must be a positive multiple of 32, got {args.imgsz}")
    check_imgsz(args.imgsz)  # and at most gnv2.utils.checks.MAX_IMGSZ
    if args.nc is not None and args.nc < 1:
        raise UserError(f"--nc must be >= 1, got {args.nc}")
    if bool(args.all) == bool(args.model):
        raise UserError("give one MODEL or --all")
    check_latency_arguments(args)
    if not args.all:
        nc = 80 if args.nc is None else args.nc
        model = None
        if str(args.model).lower().endswith(".pt"):  # trained or pruned weights: the model the file defines
            from gnv2.runtime.loader import load_model

            model = load_model(args.model).model
        _print([profile_model(args.model, nc=nc, imgsz=args.imgsz, model=model)], args.json, tables=None)
        return 0
    nc = 2 if args.nc is None else args.nc
    tables = load_grid(PAPER_GRID).tables  # the paper's tables live in configs/ablation only
    order = [r.model for t in tables for r in t.rows] + ["yolov8m"]
    known = set(list_models())
    rows = [profile_model(m, nc=nc, imgsz=args.imgsz) for m in dict.fromkeys(order) if m in known]
    note = None if args.no_latency else add_latency(rows, nc, args.imgsz, args.int8, args.latency_rounds)
    _print(rows, args.json, tables=tables, note=note)
    return 0


def add_latency(rows, nc, imgsz, int8, rounds):
    """Time every row's zoo model (random weights) in one process, into the rows; the table's note line."""
    from gnv2.export.bench import latency_formats, latency_setup, onnx_latency
    from gnv2.models import build_model

    formats = latency_formats(int8)
    timed = onnx_latency({r["model"]: (build_model(r["model"], nc=nc), imgsz) for r in rows}, formats, runs=rounds)
    for r in rows:
        r.update(latency_values(timed[r["model"]]))
        if "error" in timed[r["model"]]:
            r["latency_error"] = timed[r["model"]]["error"]
    return latency_note(latency_setup(runs=rounds), formats, imgsz)


def _print(rows, as_json, tables, note=None):
    if as_json:
        for r in rows:
            print(json.dumps(r))
        return
    by_name = {r["model"]: r for r in rows}
    base = by_name.get(BASELINE)
    if tables is None:
        print(format_table("", rows, base))
        return
    for table in tables:
        models = [r.model for r in table.rows]
        missing = [m for m in models if m not in by_name]
        print(format_table(f"{table.name}: {table.title}", [by_name[m] for m in models if m in by_name], base, note))
        if missing:
            print(f"  (not in this zoo: {', '.join(missing)})")
        print()
    listed = {r.model for t in tables for r in t.rows}
    extra = [r for r in rows if r["model"] not in listed]
    if extra:
        print(format_table("other zoo models", extra, base, note))
    for r in rows:
        if r.get("latency_error"):
            print(f"  (no latency for {r['model']}: {r['latency_error']})")


def _values(profile):
    return {key: None if profile.get(key) is None else (float(profile[key]), None) for key, *_ in COLUMNS}


def format_table(title, rows, base, note=None):
    """Markdown: params (M), GFLOPs, size (MB) and, where timed, CPU latency, each with its Δ% against ``base``
    (the ablation report's layout); ``note`` (how latency was timed, on which CPU) goes under it."""
    lines = ([f"### {title}" + (f" (nc={rows[0]['nc']}, imgsz={rows[0]['imgsz']}, Δ vs {BASELINE})" if rows else ""),
              ""] if title else [])
    columns = COMPLEXITY_COLUMNS + [c for c in COLUMNS if c[0] in LATENCY_KEYS and any(r.get(c[0]) for r in rows)]
    lines += delta_table([(r["model"], _values(r), r is base) for r in rows], columns, _values(base) if base else None)
    if note and len(columns) > len(COMPLEXITY_COLUMNS):
        lines += ["", note]
    return "\n".join(lines)
