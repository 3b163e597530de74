"""Figures of what a run saw, beside the metric plots (the reference's names): labels.jpg (the training
labels' classes, box centres and sizes), train_batch0..2.jpg (the first augmented batches with their
boxes) and val_batch0_labels.jpg / val_batch0_pred.jpg (the first validation batch: ground truth, then
predictions above 0.25).

The numbers behind labels.jpg come from ``label_statistics``, so what the figure shows can be tested.
"""

from pathlib import Path

import numpy as np
import torch

from gnv2.datasets.imageio import ImageDecodeError, read_image
from gnv2.eval.plots import MAX_LEGEND_CLASSES, class_color, new_figure, plot_prediction_grid, save_figure

MAX_BATCH_IMAGES = 16  # tiles in a batch figure, as the reference's


def label_statistics(labels, nc) -> dict:
    """``labels``: per image (N, 5) [cls, x1, y1, x2, y2] normalised (a dataset's ``labels``).

    Returns counts (nc,) boxes per class, centres (M, 2) and sizes (M, 2) as fractions of the image."""
    rows = np.concatenate([np.asarray(r, np.float64).reshape(-1, 5) for r in labels] + [np.zeros((0, 5))])
    return {"counts": np.bincount(rows[:, 0].astype(np.int64), minlength=nc)[:nc],
            "centres": (rows[:, 1:3] + rows[:, 3:5]) / 2, "sizes": rows[:, 3:5] - rows[:, 1:3]}


def plot_labels(labels, names, out_jpg):
    """labels.jpg: boxes per class, and 2-D histograms of box centres (x, y) and sizes (width, height)."""
    stats = label_statistics(labels, len(names))
    fig = new_figure((11, 3.6))
    bars, centres, sizes = fig.subplots(1, 3)
    colours = [tuple(c / 255 for c in class_color(k)[::-1]) for k in range(len(names))]
    bars.bar(np.arange(len(names)), stats["counts"], color=colours)
    bars.set_xticks(np.arange(len(names)), [str(n) for n in names] if len(names) <= MAX_LEGEND_CLASSES else [],
                    rotation=90, fontsize=7)
    bars.set(ylabel="boxes", title=f"{int(stats['counts'].sum())} boxes")
    for ax, (key, xlabel, ylabel) in ((centres, ("centres", "x", "y")), (sizes, ("sizes", "width", "height"))):
        values = stats[key]
        ax.hist2d(values[:, 0], values[:, 1], bins=50, range=[[0, 1], [0, 1]], cmap="Blues")
        ax.set(xlabel=xlabel, ylabel=ylabel, title=f"box {key} (fraction of the image)")
    centres.invert_yaxis()  # image rows grow downwards
    fig.tight_layout()
    return save_figure(fig, out_jpg)


def ground_truth_rows(boxes, classes):
    """(N, 6) rows for ``plot_prediction_grid``: the boxes with a NaN score (drawn as labels, unfiltered)."""
    boxes = np.asarray(boxes.detach().cpu() if isinstance(boxes, torch.Tensor) else boxes, np.float64).reshape(-1, 4)
    classes = np.asarray(classes.detach().cpu() if isinstance(classes, torch.Tensor) else classes).reshape(-1, 1)
    return np.concatenate([boxes, np.full((len(boxes), 1), np.nan), classes.astype(np.float64)], 1)


def plot_batch_labels(images, targets, names, out_jpg):
    """A loader batch (images (B, 3, S, S) uint8 RGB, targets (M, 6) [i, cls, xyxy px]) with its boxes."""
    targets = targets.detach().cpu().numpy() if isinstance(targets, torch.Tensor) else np.asarray(targets)
    n = min(len(images), MAX_BATCH_IMAGES)
    rows = [ground_truth_rows(targets[targets[:, 0] == i, 2:6], targets[targets[:, 0] == i, 1]) for i in range(n)]
    return plot_prediction_grid(images[:n], rows, names, out_jpg, max_images=n)


def plot_val_batch(records, names, out_dir, batch_size):
    """val_batch0_labels.jpg and val_batch0_pred.jpg from ``evaluate``'s records of the first batch (images
    re-read from their files, boxes in their pixels); a file that changed since validation is left out."""
    shown = []
    for r in records[:min(batch_size, MAX_BATCH_IMAGES)]:
        try:
            shown.append((read_image(r["path"]), r))
        except ImageDecodeError:
            continue
    if not shown:
        return []
    images = [im for im, _ in shown]
    labels = [ground_truth_rows(r["gt_boxes"], r["gt_classes"]) for _, r in shown]
    out_dir = Path(out_dir)
    return [plot_prediction_grid(images, labels, names, out_dir / "val_batch0_labels.jpg"),
            plot_prediction_grid(images, [r["pred"] for _, r in shown], names, out_dir / "val_batch0_pred.jpg")]
