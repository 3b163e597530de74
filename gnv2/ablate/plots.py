"""The report's figures: val mAP50 per epoch (the paper's Figure 8), the complexity bars and the
accuracy/cost trade-off (mAP50-95 against CPU latency and against GFLOPs, Pareto front marked).

Figures are built on matplotlib's object API with the Agg canvas, so no global pyplot state is touched.
Each function returns what it drew, which lets a test check the picture against the numbers.
"""

import io

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from gnv2.utils.fileio import atomic_write_bytes


def _save(fig, path):
    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    atomic_write_bytes(path, buf.getvalue())


def plot_curves(title, series, path) -> dict:
    """One line per row: ``series`` is [(label, [mAP50 of epoch 1, 2, ...])]; None gaps are skipped."""
    fig = Figure(figsize=(7, 4.2))
    ax = fig.add_subplot()
    drawn = {}
    for label, ys in series:
        points = [(e, y) for e, y in enumerate(ys, 1) if y is not None]
        if not points:
            continue
        xs, vals = zip(*points)
        (line,) = ax.plot(xs, vals, marker="o" if len(xs) < 30 else None, ms=3, lw=1.4, label=label)
        drawn[label] = [float(v) for v in line.get_ydata()]
    ax.set_xlabel("epoch")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_ylabel("val mAP@0.5")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    if drawn:
        ax.legend(fontsize=8, loc="best")
    _save(fig, path)
    return drawn


def plot_complexity(models, path) -> dict:
    """Params (M) and GFLOPs bars, one bar per distinct model: ``models`` is [(name, params, gflops)]."""
    names = [m[0] for m in models]
    params = [m[1] / 1e6 for m in models]
    gflops = [m[2] for m in models]
    fig = Figure(figsize=(max(6.0, 0.55 * len(names) + 2), 6.5))
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    pos = range(len(names))
    ax1.bar(pos, params, color="tab:blue")
    ax1.set_ylabel("params (M)")
    ax2.bar(pos, gflops, color="tab:orange")
    ax2.set_ylabel("GFLOPs")
    ax2.set_xticks(list(pos))
    ax2.set_xticklabels(names, rotation=50, ha="right", fontsize=8)
    for ax in (ax1, ax2):
        ax.grid(axis="y", alpha=0.3)
    fig.suptitle("model complexity")
    _save(fig, path)
    return {"names": names, "params_m": [float(b.get_height()) for b in ax1.patches],
            "gflops": [float(b.get_height()) for b in ax2.patches]}


def pareto_front(points, cost, value="mAP50-95") -> list:
    """Labels of the points no other point beats: none has a lower-or-equal ``cost`` and a higher-or-equal
    ``value`` with one of them strictly better. Sorted by cost: the best ``value`` to be had at each cost."""
    pts = [p for p in points if p[cost] is not None and p[value] is not None]
    front = [p for p in pts if not any(q[cost] <= p[cost] and q[value] >= p[value] and
                                       (q[cost] < p[cost] or q[value] > p[value]) for q in pts)]
    return [p["label"] for p in sorted(front, key=lambda p: (p[cost], -p[value]))]


def _scatter(ax, points, x, y, front=None):
    """Labelled points; those of ``front`` filled and joined by the front's staircase. What was drawn."""
    pts = [p for p in points if p[x] is not None and p[y] is not None]
    for p in pts:
        on = front is not None and p["label"] in front
        ax.scatter([p[x]], [p[y]], s=36, zorder=3, color="tab:red" if on else "white",
                   edgecolors="tab:red" if on else "tab:gray")
        ax.annotate(p["label"], (p[x], p[y]), xytext=(4, 3), textcoords="offset points", fontsize=7)
    if front:
        by_label = {p["label"]: p for p in pts}
        ax.step([by_label[k][x] for k in front], [by_label[k][y] for k in front], where="post", color="tab:red",
                lw=1.0, alpha=0.6, label="Pareto front")
        ax.legend(fontsize=7, loc="lower right")
    ax.grid(alpha=0.3)
    ax.margins(x=0.15, y=0.1)  # room for the labels of the outermost points
    return {"labels": [p["label"] for p in pts], "x": [float(p[x]) for p in pts], "y": [float(p[y]) for p in pts],
            "front": list(front or [])}


def plot_tradeoff(points, path, cpu=None) -> dict:
    """``points`` = [{label, mAP50-95, latency_ms, gflops}]: {panel: what it drew}.

    With mAP (trained rows): mAP50-95 against CPU latency and against GFLOPs, the Pareto front (the
    highest mAP at each cost) marked in each; a panel whose cost was not measured is left out. Without
    mAP (a profile-only grid): latency against GFLOPs, with the line of the grid's median ms per GFLOP,
    so a model that runs slower than its GFLOPs promise sits above it.
    """
    trained = any(p["mAP50-95"] is not None for p in points)
    if trained:
        panels = [k for k in ("latency_ms", "gflops") if any(p[k] is not None for p in points)]
    else:
        panels = ["gflops_latency"]
    if not panels:
        return {}
    fig = Figure(figsize=(6.0 * len(panels), 4.6))
    axes = fig.subplots(1, len(panels), squeeze=False)[0]
    drawn = {}
    for ax, panel in zip(axes, panels):
        if panel == "gflops_latency":
            drawn[panel] = _scatter(ax, points, "gflops", "latency_ms")
            ratios = sorted(p["latency_ms"] / p["gflops"] for p in points if p["gflops"])
            if ratios:
                slope = ratios[len(ratios) // 2]
                top = max(p["gflops"] for p in points)
                ax.plot([0, top], [0, slope * top], ls="--", color="tab:gray", lw=1,
                        label=f"median {slope:.2f} ms per GFLOP")
                ax.legend(fontsize=7, loc="upper left")
                drawn[panel]["ms_per_gflop"] = float(slope)
            ax.set_xlabel("GFLOPs")
            ax.set_ylabel("CPU latency (ms, median)")
            continue
        drawn[panel] = _scatter(ax, points, panel, "mAP50-95", pareto_front(points, panel))
        ax.set_xlabel("CPU latency (ms, median, ONNX Runtime FP32)" if panel == "latency_ms" else "GFLOPs")
        ax.set_ylabel("val mAP50-95")
    fig.suptitle("accuracy against cost" if trained else "CPU latency against GFLOPs (not trained)",
                 fontsize=10)
    if cpu and (not trained or "latency_ms" in panels):
        fig.text(0.5, -0.02, f"CPU: {cpu}", ha="center", fontsize=7)
    _save(fig, path)
    return drawn
