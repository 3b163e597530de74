"""The figures are written as real PNG images with the expected content."""

import cv2
import numpy as np
import pytest

from eval_coco_oracle import jittered_predictions, random_boxes
from gnv2.eval.metrics import Evaluator
from gnv2.eval.plots import plot_prediction_grid, plot_results_csv, save_metric_plots
from gnv2.utils.errors import DataError


def read_png(path):
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    image = cv2.imread(str(path))
    assert image is not None and image.shape[0] > 100 and image.shape[1] > 100
    return image


def test_pr_f1_curves_and_confusion_matrix_pngs(tmp_path):
    rng = np.random.default_rng(0)
    ev = Evaluator(["person", "cow"])
    for i in range(6):
        gt = random_boxes(rng, 5, 320, 240)
        cls = rng.integers(0, 2, 5)
        ev.update(i, jittered_predictions(rng, gt, cls, 2, 320, 240), gt, cls)
    m = ev.compute()
    assert m.confusion.sum() > 0
    paths = save_metric_plots(m, tmp_path / "plots")  # the reference's six names
    assert sorted(paths) == sorted(["P_curve.png", "R_curve.png", "F1_curve.png", "PR_curve.png",
                                    "confusion_matrix.png", "confusion_matrix_normalized.png"])
    for path in paths.values():
        image = read_png(path)
        assert image.std() > 5  # something was drawn
    assert not list((tmp_path / "plots").glob(".*tmp"))


def test_results_csv_plot_and_bad_csv(tmp_path):
    csv_path = tmp_path / "results.csv"
    rows = ["epoch, train/box_loss, train/cls_loss, metrics/mAP50(B), lr/pg0, note"]
    rows += [f"{e}, {2 / e:.3f}, {1 / e:.3f}, {e / 10:.3f}, 0.01, ok" for e in range(1, 6)]
    csv_path.write_text("\n".join(rows) + "\n")
    out = plot_results_csv(csv_path, tmp_path / "results.png")
    assert read_png(out).std() > 5
    (tmp_path / "empty.csv").write_text("epoch,loss\n")
    with pytest.raises(DataError, match="empty.csv"):
        plot_results_csv(tmp_path / "empty.csv", tmp_path / "x.png")
    with pytest.raises(DataError, match="not found"):
        plot_results_csv(tmp_path / "missing.csv", tmp_path / "x.png")


def test_prediction_grid_draws_boxes_in_class_colours(tmp_path):
    images = np.zeros((4, 3, 160, 160), dtype=np.uint8)  # a loader batch: CHW RGB
    preds = [np.array([[20, 20, 120, 120, 0.9, i % 2]], dtype=np.float32) for i in range(4)]
    preds[3] = np.zeros((0, 6), dtype=np.float32)
    out = plot_prediction_grid(images, preds, ["person", "cow"], tmp_path / "val_batch0_pred.png", tile=160)
    grid = read_png(out)
    assert grid.shape == (320, 320, 3)
    tiles = [grid[r:r + 160, c:c + 160] for r in (0, 160) for c in (0, 160)]
    assert all(t.max() > 0 for t in tiles[:3]) and tiles[3].max() == 0  # the empty prediction draws nothing
    edge = lambda t: tuple(int(v) for v in t[70, 20])  # a pixel on the left edge of the box
    assert edge(tiles[0]) == edge(tiles[2]) != edge(tiles[1])  # same class, same colour
