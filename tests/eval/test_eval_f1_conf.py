"""The deploy confidence (best-F1) chosen from validation matches, the F1-confidence figure, and results.png's
panels (train losses, val losses, metrics, learning rate; no timing panels)."""

import cv2
import numpy as np
import pytest

from gnv2.eval.metrics import Evaluator
from gnv2.eval.plots import plot_f1_curve, plot_results_csv, read_results_csv, results_panels
from gnv2.train.records import COLUMNS, LEGACY_COLUMNS, METRIC_COLUMNS


def scored(true_scores, false_scores, n_images=4):
    """An Evaluator where every image has one person: found at ``true_scores``, plus false boxes elsewhere."""
    ev = Evaluator(["person", "cow"])
    gt = np.array([[10.0, 10.0, 50.0, 50.0]])
    for i in range(n_images):
        preds = [[10, 10, 50, 50, s, 0] for s in true_scores[i:i + 1]]
        preds += [[60 + 5 * j, 60, 90 + 5 * j, 90, s, 0] for j, s in enumerate(false_scores)]
        ev.update(i, np.array(preds, float).reshape(-1, 6), gt, np.array([0]))
    return ev.compute()


def test_deploy_conf_is_the_best_f1_confidence():
    # true boxes score 0.8, false ones 0.3: F1 peaks just below 0.8 (precision is interpolated between the
    # scores, YOLO's curve) and drops towards 0.3 as the false boxes come in and above 0.8 as recall goes
    m = scored([0.8] * 4, [0.3, 0.3])
    assert 0.6 < m.deploy_conf < 0.8 and m.deploy_conf == round(m.best_conf, 4)
    assert m.precision > 0.95 and m.recall == 1.0  # P and R are reported at that same confidence
    f1 = m.f1_curve[0]
    assert f1[np.searchsorted(m.conf_grid, m.deploy_conf)] > 0.95 > f1[np.searchsorted(m.conf_grid, 0.35)]


def test_no_true_positive_gives_no_deploy_conf():
    """A threshold of 0 would keep every box: a model that finds nothing saves no confidence."""
    m = scored([], [0.9, 0.5])
    assert m.map == 0 and m.deploy_conf is None


def test_f1_curve_png(tmp_path):
    out = plot_f1_curve(scored([0.8] * 4, [0.3, 0.3]), tmp_path / "F1_curve.png")
    image = cv2.imread(str(out))
    assert image.shape[0] > 100 and image.std() > 5


@pytest.mark.parametrize("layout, metric_names", [(COLUMNS, list(METRIC_COLUMNS.values())),
                                                   (LEGACY_COLUMNS, list(METRIC_COLUMNS))])  # new and previous
def test_results_png_has_loss_and_metric_panels_not_one_per_column(tmp_path, layout, metric_names):
    csv_path = tmp_path / "results.csv"
    rows = [",".join(layout)]
    precision = metric_names[0]
    for e in range(1, 4):
        values = {c: 1.0 / e for c in layout}
        values.update({"epoch": e, precision: "" if e == 1 else 0.1 * e})  # an unvalidated epoch: empty cells
        rows.append(",".join(str(values[c]) for c in layout))
    csv_path.write_text("\n".join(rows) + "\n")
    columns = read_results_csv(csv_path)
    assert np.isnan(columns[precision][0]) and columns[precision][2] == 0.1 * 3
    panels = results_panels({k: v for k, v in columns.items() if k != "epoch"})
    assert panels == {"train losses": ["train/box_loss", "train/cls_loss", "train/dfl_loss"],
                      "val losses": ["val/box_loss", "val/cls_loss", "val/dfl_loss"],
                      "metrics": metric_names,
                      "learning rate": ["lr/pg0", "lr/pg1", "lr/pg2"]}
    image = cv2.imread(str(plot_results_csv(csv_path, tmp_path / "results.png")))
    assert image.shape[1] > 3 * image.shape[0]  # one row of panels
