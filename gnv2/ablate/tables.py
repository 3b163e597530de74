"""The Δ-table: numbers per model with their change against a baseline, in the paper's layout.

One renderer for what ``gnv2 profile --all`` prints and what the ablation report writes. A column is
(key, header, higher is better, cell format); a row's value is (mean, std or None) or None (not measured).
Each column is followed by its Δ% against the baseline's values; the best value of a column is bold
when more than one row has it. Latency columns appear where latency was measured, with a note of how
and on which CPU (``latency_note``). Pure string work: importing it loads neither torch nor matplotlib.
"""

COLUMNS = [
    ("mAP50", "mAP50 (%)", True, lambda v: f"{100 * v:.2f}"),
    ("mAP50-95", "mAP50-95 (%)", True, lambda v: f"{100 * v:.2f}"),
    ("params", "params (M)", False, lambda v: f"{v / 1e6:.3f}"),
    ("gflops", "GFLOPs", False, lambda v: f"{v:.3f}"),
    ("size_mb", "size (MB)", False, lambda v: f"{v:.2f}"),
    ("latency_ms", "CPU ms", False, lambda v: f"{v:.2f}"),
    ("latency_p90_ms", "CPU p90 ms", False, lambda v: f"{v:.2f}"),
    ("int8_ms", "INT8 ms", False, lambda v: f"{v:.2f}"),
    ("int8_p90_ms", "INT8 p90 ms", False, lambda v: f"{v:.2f}"),
]
METRIC_KEYS = ("mAP50", "mAP50-95")
LATENCY_KEYS = ("latency_ms", "latency_p90_ms", "int8_ms", "int8_p90_ms")  # shown where measured
COMPLEXITY_COLUMNS = [c for c in COLUMNS if c[0] not in METRIC_KEYS + LATENCY_KEYS]
LATENCY_FIELDS = {"onnx": ("latency_ms", "latency_p90_ms"), "onnx-int8": ("int8_ms", "int8_p90_ms")}


def latency_values(timed) -> dict:
    """{latency_ms, latency_p90_ms, int8_ms, int8_p90_ms} from one row's {format: {median_ms, p90_ms}}."""
    out = dict.fromkeys(LATENCY_KEYS)
    for fmt, (median, p90) in LATENCY_FIELDS.items():
        if isinstance((timed or {}).get(fmt), dict):
            out[median], out[p90] = timed[fmt]["median_ms"], timed[fmt]["p90_ms"]
    return out


def latency_note(setup, formats, imgsz) -> str:
    """The line under a table with latency: how and on which CPU it was measured (only comparable there)."""
    kinds = " and ".join({"onnx": "FP32", "onnx-int8": "INT8 (onnx-int8)"}[f] for f in formats)
    return (f"Latency: ONNX Runtime {setup['onnxruntime']} on CPU, {kinds}, batch {setup['batch']}, imgsz {imgsz}, "
            f"{setup['threads']} intra-op threads; median and p90 of {setup['rounds']} interleaved rounds (every "
            f"row once per round, after {setup['warmup']} warm-up calls). CPU: {setup['cpu']}.")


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
