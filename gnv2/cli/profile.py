"""`gnv2 profile MODEL | --all`: params, GFLOPs (thop), FP16 size, as JSON lines or the paper's tables."""

import json

from gnv2.ablate.tables import COMPLEXITY_COLUMNS, delta_table
from gnv2.utils.errors import UserError

BASELINE = "yolov8s"


def add_arguments(p):
    p.add_argument("model", nargs="?", help="zoo name (yolov8s, gnv2, ...) or a model YAML path")
    p.add_argument("--all", action="store_true", help="every zoo model, as the paper's tables")
    p.add_argument("--nc", type=int, default=None, help="number of classes (default: 80 for one model, 2 for --all)")
    p.add_argument("--imgsz", type=int, default=640, help="square input size, a multiple of 32")
    p.add_argument("--json", action="store_true", help="one JSON object per line")


def run(args):
    from gnv2.ablate.grid import PAPER_GRID, load_grid
    from gnv2.models import list_models
    from gnv2.models.profile import profile_model

    if args.imgsz < 32 or args.imgsz % 32:
        raise UserError(f"--imgsz must be a positive multiple of 32, got {args.imgsz}")
    if args.nc is not None and args.nc < 1:
        raise UserError(f"--nc must be >= 1, got {args.nc}")
    if bool(args.all) == bool(args.model):
        raise UserError("give one MODEL or --all")
    if not args.all:
        nc = 80 if args.nc is None else args.nc
        _print([profile_model(args.model, nc=nc, imgsz=args.imgsz)], args.json, tables=None)
        return 0
    nc = 2 if args.nc is None else args.nc
    tables = load_grid(PAPER_GRID).tables  # the paper's tables live in configs/ablation only
    order = [r.model for t in tables for r in t.rows] + ["yolov8m"]
    known = set(list_models())
    rows = [profile_model(m, nc=nc, imgsz=args.imgsz) for m in dict.fromkeys(order) if m in known]
    _print(rows, args.json, tables=tables)
    return 0


def _print(rows, as_json, tables):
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
        print(format_table(f"{table.name}: {table.title}", [by_name[m] for m in models if m in by_name], base))
        if missing:
            print(f"  (not in this zoo: {', '.join(missing)})")
        print()
    listed = {r.model for t in tables for r in t.rows}
    extra = [r for r in rows if r["model"] not in listed]
    if extra:
        print(format_table("other zoo models", extra, base))


def _values(profile):
    return {key: (float(profile[key]), None) for key, *_ in COMPLEXITY_COLUMNS}


def format_table(title, rows, base):
    """Markdown: params (M), GFLOPs, size (MB), each with its Δ% against ``base`` (the ablation report's layout)."""
    lines = ([f"### {title}" + (f" (nc={rows[0]['nc']}, imgsz={rows[0]['imgsz']}, Δ vs {BASELINE})" if rows else ""),
              ""] if title else [])
    lines += delta_table([(r["model"], _values(r), r is base) for r in rows], COMPLEXITY_COLUMNS,
                         _values(base) if base else None)
    return "\n".join(lines)
