"""The run-folder figures a reference user looks for, after one tiny training: P, R, F1 and PR curves, the
raw and the column-normalised confusion matrix, labels.jpg, train_batch0..2.jpg, val_batch0_labels.jpg and
val_batch0_pred.jpg; each a real image of the size its layout gives, and the numbers behind them checked."""

from pathlib import Path

import cv2
import numpy as np
import pytest

from eval_coco_oracle import jittered_predictions, random_boxes
from gnv2.datasets import load_data_config
from gnv2.datasets.dataset import YoloDataset
from gnv2.datasets.synth import generate
from gnv2.eval.metrics import Evaluator
from gnv2.eval.plots import normalized_confusion
from gnv2.eval.run_figures import label_statistics
from gnv2.eval.validate import validate_weights
from gnv2.train import train

METRIC_FIGURES = ["P_curve.png", "R_curve.png", "F1_curve.png", "PR_curve.png", "confusion_matrix.png",
                  "confusion_matrix_normalized.png"]
TILE = 320  # plot_prediction_grid's tile: a grid of n images is ceil(sqrt(n)) columns of TILE px


def grid_shape(n):
    cols = int(np.ceil(np.sqrt(n)))
    return (int(np.ceil(n / cols)) * TILE, cols * TILE, 3)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    root = tmp_path_factory.mktemp("figures")
    data = generate(root / "data", n=24, imgsz=64, seed=1)  # 19 train, 5 val images
    run = train("yolov8n", data, out=root, name="run", imgsz=64, batch=8, nbs=8, workers=0, epochs=1,
                warmup_epochs=0, close_mosaic=0, plots=True, conv_kernel="direct")
    return data, run


def decoded(path: Path):
    assert path.is_file(), f"{path.name} missing"
    image = cv2.imread(str(path))
    assert image is not None, f"{path.name} does not decode"
    return image


def test_every_run_folder_figure_is_written_as_an_image(trained):
    data, run = trained
    cfg = load_data_config(data)
    n_train, n_val = (len(YoloDataset(cfg[s], cfg["names"], 64, augment=False)) for s in ("train", "val"))
    assert (n_train, n_val) == (19, 5)
    for name in METRIC_FIGURES + ["results.png", "labels.jpg"]:
        image = decoded(run / name)
        assert image.shape[0] >= 400 and image.shape[1] >= 700 and image.std() > 5, name
    # train batches of 8, 8 and 3 images; the first val batch holds all 5 val images
    for i, n in enumerate((8, 8, 3)):
        assert decoded(run / f"train_batch{i}.jpg").shape == grid_shape(n)
    assert not (run / "train_batch3.jpg").exists()
    labels, pred = decoded(run / "val_batch0_labels.jpg"), decoded(run / "val_batch0_pred.jpg")
    assert labels.shape == pred.shape == grid_shape(n_val)
    assert np.abs(labels.astype(int) - pred.astype(int)).sum() > 0  # boxes drawn: ground truth != predictions
    assert not list(run.glob(".*.tmp"))


def test_the_numbers_behind_labels_jpg_are_the_training_labels(trained):
    data, _ = trained
    cfg = load_data_config(data)
    dataset = YoloDataset(cfg["train"], cfg["names"], 64, augment=False)
    classes, boxes = [], []
    for image in dataset.files:  # the label files themselves: class cx cy w h, normalised
        text = Path(str(image).replace("/images/", "/labels/")).with_suffix(".txt")
        rows = np.loadtxt(text, ndmin=2) if text.is_file() and text.read_text().strip() else np.zeros((0, 5))
        classes += list(rows[:, 0].astype(int))
        boxes += list(rows[:, 1:])
    stats = label_statistics(dataset.labels, len(cfg["names"]))
    assert stats["counts"].tolist() == np.bincount(classes, minlength=2).tolist() and sum(classes) > 0
    boxes = np.array(boxes)
    order = np.lexsort(boxes.T[::-1])
    got = np.concatenate([stats["centres"], stats["sizes"]], 1)
    np.testing.assert_allclose(got[np.lexsort(got.T[::-1])], boxes[order], atol=1e-6)


def test_confusion_matrix_columns_are_the_true_boxes_and_normalise_to_one(trained):
    data, run = trained
    metrics = validate_weights(run / "weights" / "best.pt", data, workers=0, progress=False)
    raw = metrics.confusion
    assert raw[:, :-1].sum(0).tolist() == metrics.gt_counts.tolist()  # every true box lands in its column
    np.testing.assert_allclose(normalized_confusion(raw)[:, :-1].sum(0), 1.0)

    rng = np.random.default_rng(0)  # and on detections that do hit, miss and confuse classes
    ev = Evaluator(["person", "cow", "sheep"])
    for i in range(8):
        gt, cls = random_boxes(rng, 6, 320, 240), rng.integers(0, 3, 6)
        ev.update(i, jittered_predictions(rng, gt, cls, 3, 320, 240), gt, cls)
    m = ev.compute()
    norm = normalized_confusion(m.confusion)
    filled = m.confusion.sum(0) > 0
    np.testing.assert_allclose(norm[:, filled].sum(0), 1.0)
    assert (norm[:, ~filled] == 0).all() and 0 < norm[np.arange(3), np.arange(3)].min() < 1
