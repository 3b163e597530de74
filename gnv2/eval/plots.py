"""PNG figures of a run: PR and F1 curves, confusion matrix, training curves and a grid of labelled predictions.

Figures are drawn on ``matplotlib.figure.Figure`` with an explicit Agg canvas, never through pyplot,
so no backend or other global matplotlib state is touched (safe in DataLoader workers and under DDP).
"""

import csv
import io
import math
from pathlib import Path

import cv2
import numpy as np
import torch
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from gnv2.utils.defaults import load_deploy_defaults
from gnv2.utils.errors import DataError
from gnv2.utils.fileio import atomic_write_bytes

MAX_LEGEND_CLASSES = 20  # more classes than this are drawn in grey without a legend entry each


def new_figure(figsize):
    fig = Figure(figsize=figsize, dpi=150)
    FigureCanvasAgg(fig)
    return fig


def save_figure(fig, out_png):
    """Render to memory, then write atomically so a half-drawn image never appears under the final name.
    The format is the suffix's (.png; .jpg through matplotlib's Pillow)."""
    buf = io.BytesIO()
    fig.savefig(buf, format=Path(out_png).suffix.lstrip(".").lower() or "png")
    atomic_write_bytes(out_png, buf.getvalue())
    return Path(out_png)


def plot_pr_curve(metrics, out_png):
    """Precision-recall at IoU 0.5 (COCO's interpolated curve) for each class with ground truth, and their mean."""
    fig = new_figure((7, 5))
    ax = fig.add_subplot()
    present = np.flatnonzero(metrics.gt_counts > 0)
    labelled = len(present) <= MAX_LEGEND_CLASSES
    for k in present:
        ap50 = metrics.ap[0, k]
        kwargs = {"label": f"{metrics.names[k]} {ap50:.3f}"} if labelled else {"color": "grey"}
        ax.plot(metrics.pr_recall, metrics.pr_precision[k], linewidth=1, **kwargs)
    if len(present):
        mean = metrics.pr_precision[present].mean(0)
        ax.plot(metrics.pr_recall, mean, linewidth=3, color="blue", label=f"all classes {metrics.map50:.3f} mAP@0.5")
    ax.set(xlabel="Recall", ylabel="Precision", xlim=(0, 1), ylim=(0, 1.01), title="Precision-Recall (IoU 0.5)")
    ax.legend(loc="lower left", fontsize=7)
    return save_figure(fig, out_png)


def normalized_confusion(confusion):
    """Each column (a true class, or background) divided by its total: where that class's boxes went.
    A column with no boxes stays zero."""
    matrix = np.asarray(confusion, dtype=np.float64)
    return matrix / np.maximum(matrix.sum(0, keepdims=True), 1e-9)


def plot_confusion_matrix(metrics, out_png, normalize=True):
    """``metrics.confusion``: rows predicted class, columns true class, plus a background row (missed boxes)
    and column (spurious detections). ``normalize`` divides each column by its total, so a column reads
    as "where did this class's boxes go".
    """
    matrix = normalized_confusion(metrics.confusion) if normalize else np.asarray(metrics.confusion, np.float64)
    names = metrics.names
    labels = [str(n) for n in names] + ["background"]
    n = len(labels)
    size = min(4 + 0.4 * n, 16)
    fig = new_figure((size + 1, size))
    ax = fig.add_subplot()
    image = ax.imshow(matrix, cmap="Blues", vmin=0.0)
    fig.colorbar(image, ax=ax, fraction=0.046)
    ticks = np.arange(n)
    show_labels = n <= 31
    ax.set_xticks(ticks, labels if show_labels else [], rotation=90, fontsize=7)
    ax.set_yticks(ticks, labels if show_labels else [], fontsize=7)
    if n <= 31:
        for (i, j), v in np.ndenumerate(matrix):
            if v > 0:
                ax.text(j, i, f"{v:.2f}" if normalize else f"{int(v)}", ha="center", va="center", fontsize=6,
                        color="white" if v > 0.5 * matrix.max() else "black")
    ax.set(xlabel="True", ylabel="Predicted", title="Confusion matrix" + (" (column-normalised)" if normalize else ""))
    fig.tight_layout()
    return save_figure(fig, out_png)


def _cell(text):
    """A results.csv cell as a float; an empty cell (an epoch that was not validated) is NaN, a gap in the line."""
    return float("nan") if not text.strip() else float(text)


def read_results_csv(csv_path):
    """Columns of a results.csv as {name: float array}; headers may be padded, non-numeric columns are dropped."""
    path = Path(csv_path)
    if not path.is_file():
        raise DataError(f"{path}: results file not found")
    with open(path, newline="") as f:
        rows = [r for r in csv.reader(f) if r]
    if len(rows) < 2:
        raise DataError(f"{path}: needs a header row and at least one data row, found {len(rows)} row(s)")
    header = [h.strip() for h in rows[0]]
    columns = {}
    for col, name in enumerate(header):
        try:
            columns[name] = np.array([_cell(r[col]) for r in rows[1:]])
        except (ValueError, IndexError):
            continue
    return columns


METRIC_COLUMNS = ("P", "R", "mAP50", "mAP50-95")


def results_panels(columns):
    """{panel title: [column names]}: train losses, validation losses, metrics and (small) learning rate.

    Timing columns and the summed loss are left out: a panel per column buries the curves people read.
    Reference-style names (``metrics/mAP50(B)``) land in the metrics panel too.
    """
    def loss(name, prefix):
        return name.startswith(prefix) and "loss" in name and "total" not in name

    panels = {
        "train losses": [c for c in columns if loss(c, "train/")],
        "val losses": [c for c in columns if loss(c, "val/")],
        "metrics": [c for c in columns if c in METRIC_COLUMNS or c.startswith("metrics/")],
        "learning rate": [c for c in columns if c.startswith("lr/")],
    }
    return {title: names for title, names in panels.items() if names}


def plot_results_csv(csv_path, out_png):
    """The training curves of a results.csv against epoch: losses, validation losses, metrics, learning rate."""
    columns = read_results_csv(csv_path)
    x = columns.pop("epoch", None)
    panels = results_panels(columns)
    if not panels:
        raise DataError(f"{csv_path}: no loss, metric or learning-rate columns to plot")
    if x is None:
        x = np.arange(1, len(next(iter(columns.values()))) + 1)
    ratios = [1.5 if title == "learning rate" else 3 for title in panels]
    fig = new_figure((1.3 * sum(ratios), 3.2))
    axes = fig.subplots(1, len(panels), squeeze=False, gridspec_kw={"width_ratios": ratios})[0]
    for ax, (title, names) in zip(axes, panels.items()):
        for name in names:
            ax.plot(x, columns[name], marker=".", linewidth=1.5, label=name.split("/", 1)[-1])
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("epoch", fontsize=8)
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.tick_params(labelsize=7)
        if title == "metrics":
            ax.set_ylim(0, 1.02)  # fractions: a flat curve near zero stays visibly near zero
        if title != "learning rate" or len(names) > 1:
            ax.legend(fontsize=7)
    fig.tight_layout()
    return save_figure(fig, out_png)


CONFIDENCE_CURVES = {"F1": "f1_curve", "P": "p_curve", "R": "r_curve"}  # figure prefix -> DetMetrics array


def plot_confidence_curve(metrics, out_png, which="F1"):
    """Precision, recall or F1 (``which``) against confidence at IoU 0.5 per class and their mean, marking
    the best-F1 confidence (where P and R are reported, the one saved with the weights as the deploy default)."""
    curve = getattr(metrics, CONFIDENCE_CURVES[which])
    fig = new_figure((7, 5))
    ax = fig.add_subplot()
    present = np.flatnonzero(metrics.gt_counts > 0)
    labelled = len(present) <= MAX_LEGEND_CLASSES
    for k in present:
        kwargs = {"label": str(metrics.names[k])} if labelled else {"color": "grey"}
        ax.plot(metrics.conf_grid, curve[k], linewidth=1, **kwargs)
    if len(present):
        mean = curve[present].mean(0)
        conf = metrics.best_conf
        value = float(mean[int(np.argmin(np.abs(metrics.conf_grid - conf)))])
        ax.plot(metrics.conf_grid, mean, linewidth=3, color="blue", label=f"all classes {value:.2f} at {conf:.3f}")
        ax.axvline(conf, color="blue", linestyle=":", linewidth=1)
    title = {"F1": "F1", "P": "Precision", "R": "Recall"}[which]
    ax.set(xlabel="Confidence", ylabel=title, xlim=(0, 1), ylim=(0, 1.01), title=f"{title}-Confidence (IoU 0.5)")
    ax.legend(loc="lower left", fontsize=7)
    return save_figure(fig, out_png)


def plot_f1_curve(metrics, out_png):
    return plot_confidence_curve(metrics, out_png, "F1")


def save_metric_plots(metrics, out_dir):
    """The figures every validation writes, under the reference's names: P_curve.png, R_curve.png,
    F1_curve.png, PR_curve.png, confusion_matrix.png (counts) and confusion_matrix_normalized.png; {name: path}.
    Nothing is drawn for metrics without curves (an evaluation that saw no image)."""
    out_dir = Path(out_dir)
    if metrics.gt_counts is None or metrics.confusion is None:
        return {}
    paths = {f"{which}_curve.png": plot_confidence_curve(metrics, out_dir / f"{which}_curve.png", which)
             for which in ("P", "R", "F1")}
    paths["PR_curve.png"] = plot_pr_curve(metrics, out_dir / "PR_curve.png")
    paths["confusion_matrix.png"] = plot_confusion_matrix(metrics, out_dir / "confusion_matrix.png", normalize=False)
    paths["confusion_matrix_normalized.png"] = plot_confusion_matrix(
        metrics, out_dir / "confusion_matrix_normalized.png")
    return paths


def class_color(k):
    """A distinct, stable BGR colour per class index (golden-angle hue steps)."""
    hue = int((k * 137.508) % 180)
    hsv = np.uint8([[[hue, 220, 230]]])
    return tuple(int(c) for c in cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)[0, 0])


def draw_detections(image, pred, names, conf=None):
    """A copy of a BGR uint8 image with boxes and 'name score' labels for detections above ``conf``.
    A NaN score marks a ground-truth box: always drawn, labelled with its name alone. ``conf`` None: the
    deploy default (configs/deploy/defaults.yaml), what a user of the weights would see."""
    conf = load_deploy_defaults()["conf"] if conf is None else conf
    out = np.ascontiguousarray(image).copy()
    pred = pred.detach().cpu().numpy() if isinstance(pred, torch.Tensor) else np.asarray(pred)
    pred = pred.reshape(-1, 6)
    thickness = max(1, round(sum(out.shape[:2]) / 600))
    for x1, y1, x2, y2, score, cls in pred[~(pred[:, 4] < conf)]:
        k = int(cls)
        color = class_color(k)
        p1, p2 = (int(x1), int(y1)), (int(x2), int(y2))
        cv2.rectangle(out, p1, p2, color, thickness, cv2.LINE_AA)
        label = f"{names[k] if k < len(names) else k}" + ("" if np.isnan(score) else f" {score:.2f}")
        (tw, th), base = cv2.getTextSize(label, cv2.FONT_HERSHEY_SIMPLEX, 0.4, 1)
        top = max(p1[1] - th - base, 0)
        cv2.rectangle(out, (p1[0], top), (p1[0] + tw, top + th + base), color, -1)
        cv2.putText(out, label, (p1[0], top + th), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
    return out


def _to_bgr_list(images, rgb):
    """HxWx3 arrays (dataset items, BGR) or a (B, 3, H, W) batch (the loader's, RGB) as a list of BGR HxWx3."""
    if isinstance(images, torch.Tensor):
        images = images.detach().cpu().numpy()
    if isinstance(images, np.ndarray) and images.ndim == 4 and images.shape[1] == 3:
        rgb = True if rgb is None else rgb
        images = images.transpose(0, 2, 3, 1)
    out = []
    for im in images:
        im = np.asarray(im)
        if im.dtype != np.uint8:
            raise TypeError(f"plot_prediction_grid needs uint8 images, got {im.dtype}")
        out.append(np.ascontiguousarray(im[..., ::-1] if rgb else im))
    return out


def plot_prediction_grid(images, preds, names, out_png, conf=None, max_images=16, tile=320, rgb=None):
    """Tile up to ``max_images`` images with their detections into one labelled image (format by suffix).

    ``preds`` are (N, 6) [x1, y1, x2, y2, score, cls] in each image's pixels. ``rgb`` says the channel
    order; by default a (B, 3, H, W) batch is taken as RGB (the loader's) and HxWx3 images as BGR.
    """
    ims = _to_bgr_list(images, rgb)[:max_images]
    if not ims:
        raise ValueError("plot_prediction_grid needs at least one image")
    cols = math.ceil(math.sqrt(len(ims)))
    rows = math.ceil(len(ims) / cols)
    canvas = np.full((rows * tile, cols * tile, 3), 114, dtype=np.uint8)
    for i, (im, pred) in enumerate(zip(ims, preds)):
        scale = tile / max(im.shape[:2])  # resize first, so labels are drawn at a readable size
        h, w = min(round(im.shape[0] * scale), tile), min(round(im.shape[1] * scale), tile)
        pred = pred.detach().cpu().numpy() if isinstance(pred, torch.Tensor) else np.asarray(pred)
        pred = pred.reshape(-1, 6) * np.array([scale] * 4 + [1, 1])
        r, c = divmod(i, cols)
        resized = cv2.resize(im, (w, h), interpolation=cv2.INTER_AREA)
        canvas[r * tile:r * tile + h, c * tile:c * tile + w] = draw_detections(resized, pred, names, conf)
    ok, encoded = cv2.imencode(Path(out_png).suffix or ".png", canvas)
    if not ok:
        raise ValueError(f"cannot encode an image with suffix {Path(out_png).suffix!r}")
    atomic_write_bytes(out_png, encoded.tobytes())
    return Path(out_png)
