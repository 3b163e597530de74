"""The Δ-table: numbers per model with their change against a baseline, in the paper's layout.

One renderer for what ``gnv2 profile --all`` prints and what the ablation report writes. A column is
(key, header, higher is better, cell format); a row's value is (mean, std or None) or None (not measured).
Each column is followed by its Δ% against the baseline's values; the best value of a column is bold
when more than one row has it. Pure string work: importing it loads neither torch nor matplotlib.
"""

COLUMNS = [
    ("mAP50", "mAP50 (%)", True, lambda v: f"{100 * v:.2f}"),
    ("mAP50-95", "mAP50-95 (%)", True, lambda v: f"{100 * v:.2f}"),
    ("params", "params (M)", False, lambda v: f"{v / 1e6:.3f}"),
    ("gflops", "GFLOPs", False, lambda v: f"{v:.3f}"),
    ("size_mb", "size (MB)", False, lambda v: f"{v:.2f}"),
]
METRIC_KEYS = ("mAP50", "mAP50-95")
COMPLEXITY_COLUMNS = [c for c in COLUMNS if c[0] not in METRIC_KEYS]


def delta(value, ref) -> str:
    if value is None or ref is None or not ref[0]:
        return "—"
    return f"{100.0 * (value[0] - ref[0]) / ref[0]:+.2f}"


def cell(value, fmt, bold) -> str:
    """'mean' or 'mean ± std'; a std of exactly 0 (params across seeds) is not worth printing."""
    if value is None:
        return "—"
    mean, std = value
    text = fmt(mean) + (f" ± {fmt(std)}" if std else "")
    return f"**{text}**" if bold else text


def delta_table(rows, columns, base, status=None) -> list:
    """Markdown lines of ``rows`` = [(name, {key: value}, is_baseline)], Δ% against ``base`` ({key: value}).

    The baseline's own Δ cells are "—"; ``status``, one text per row, adds a last column.
    """
    best = {}
    for key, _, higher, fmt in columns:
        present = [values[key][0] for _, values, _ in rows if values[key] is not None]
        if len(present) > 1:
            best[key] = fmt(max(present) if higher else min(present))
    head = ["model"] + [h for _, h, *_ in columns for h in (h, "Δ%")] + (["status"] if status else [])
    lines = ["| " + " | ".join(head) + " |", "|---" + "|---:" * (2 * len(columns)) + ("|---|" if status else "|")]
    for i, (name, values, is_baseline) in enumerate(rows):
        cells = [name]
        for key, _, _, fmt in columns:
            v = values[key]
            cells.append(cell(v, fmt, v is not None and best.get(key) == fmt(v[0])))
            cells.append("—" if is_baseline or base is None else delta(v, base[key]))
        lines.append("| " + " | ".join(cells + ([status[i]] if status else [])) + " |")
    return lines
