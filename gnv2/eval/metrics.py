"""The Evaluator: one object fed image by image by `val`, the epoch-end validation and the ablation grid.

AP is COCO's (what pycocotools' COCOeval reports for box AP over all areas, no crowd): greedy
score-ordered matching per image and class at IoU 0.50:0.05:0.95, 101-point interpolated precision,
mean over the classes that have ground truth. P and R are YOLO's: at the confidence where the
class-mean F1 at IoU 0.5 peaks. Matching happens in ``update`` so only a few small arrays per image
are kept; the raw inputs are kept too, so the same run can be written out as COCO json and
re-scored by pycocotools.

Unlike COCOeval's ``maxDets``, no per-image cap is applied here: cap in postprocess (``max_det``).
"""

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from . import curves
from .coco import assign_image_ids, write_gt_json, write_predictions_json
from .matching import IOU_THRESHOLDS, match_greedy, pairwise_iou, update_confusion, within_class


def fitness(metrics) -> float:
    """The one number ``best.pt`` is chosen by: mostly mAP50-95, a little mAP50 (YOLOv8's weighting)."""
    return 0.1 * float(metrics.map50) + 0.9 * float(metrics.map)


def is_new_best(fit, best_fit) -> bool:
    """The best-epoch rule: a higher fitness, or any validated epoch while every earlier one scored zero."""
    return fit > best_fit or best_fit == 0.0


@dataclass
class DetMetrics:
    """Scores of one evaluation, plus the curves the plots draw. Arrays are indexed by class."""

    names: list
    map50: float = 0.0
    map: float = 0.0
    map75: float = 0.0
    precision: float = 0.0
    recall: float = 0.0
    per_class: dict = field(default_factory=dict)  # name -> {"AP50", "AP50-95", "P", "R", "n"}; classes with GT
    ap: np.ndarray = None  # (10, nc) AP per IoU threshold; NaN for classes without ground truth
    gt_counts: np.ndarray = None  # (nc,) ground-truth boxes per class
    pr_recall: np.ndarray = field(default_factory=lambda: curves.RECALL_THRESHOLDS.copy())  # (101,)
    pr_precision: np.ndarray = None  # (nc, 101) interpolated precision at IoU 0.5; NaN without GT
    conf_grid: np.ndarray = field(default_factory=lambda: curves.CONF_GRID.copy())  # (1000,)
    p_curve: np.ndarray = None  # (nc, 1000) precision vs confidence at IoU 0.5
    r_curve: np.ndarray = None
    f1_curve: np.ndarray = None
    best_conf: float = 0.0  # confidence at which precision/recall are reported
    confusion: np.ndarray = None  # (nc+1, nc+1): rows predicted, columns true, index nc = background
    n_images: int = 0
    loss: np.ndarray = None  # (box, cls, dfl) training loss on these images, when evaluate was given a loss_fn

    @property
    def fitness(self):
        return fitness(self)

    @property
    def deploy_conf(self):
        """The confidence to deploy with: where the class-mean F1 peaks (where P and R are reported); None
        when no class has a true positive there, since a threshold of 0 would keep every box."""
        if self.f1_curve is None or self.gt_counts is None or not (self.gt_counts > 0).any():
            return None
        best = int(np.argmin(np.abs(self.conf_grid - self.best_conf)))
        f1 = float(self.f1_curve[self.gt_counts > 0, best].mean())
        return round(float(self.best_conf), 4) if f1 > 0 else None

    def as_dict(self):
        """The object `gnv2 val --json` prints: plain floats and ints only."""
        return {
            "mAP50": float(self.map50),
            "mAP50-95": float(self.map),
            "P": float(self.precision),
            "R": float(self.recall),
            "per_class": {k: dict(v) for k, v in self.per_class.items()},
        }

    def table(self):
        """A fixed-width summary (all classes, then each class with ground truth) for logs and the CLI."""
        n_all = int(np.sum(self.gt_counts)) if self.gt_counts is not None else 0
        rows = [("class", "n", "P", "R", "mAP50", "mAP50-95"),
                ("all", n_all, self.precision, self.recall, self.map50, self.map)]
        rows += [(name, c["n"], c["P"], c["R"], c["AP50"], c["AP50-95"]) for name, c in self.per_class.items()]
        head = "{:>20} {:>7} {:>7} {:>7} {:>7} {:>9}".format(*rows[0])
        body = ["{:>20} {:>7} {:7.3f} {:7.3f} {:7.3f} {:9.3f}".format(*r) for r in rows[1:]]
        return "\n".join([head] + body)


@dataclass
class _ImageRecord:
    pred: np.ndarray  # (N, 6) sorted by decreasing score (stable)
    tp: np.ndarray  # (10, N) bool
    gt_boxes: np.ndarray  # (M, 4)
    gt_classes: np.ndarray  # (M,)
    shape: tuple = None  # (h, w) of the original image


class Evaluator:
    """Accumulates predictions and ground truth per image; ``compute()`` turns them into DetMetrics."""

    def __init__(self, names, confusion_conf=0.25, confusion_iou=0.45):
        self.names = [str(n) for n in names]
        self.nc = len(self.names)
        self.confusion_conf = confusion_conf
        self.confusion_iou = confusion_iou
        self.confusion = np.zeros((self.nc + 1, self.nc + 1), dtype=np.int64)
        self._records = {}

    def __len__(self):
        return len(self._records)

    def update(self, image_id, pred, gt_boxes, gt_classes, image_shape=None):
        """Add one image: ``pred`` (N, 6) [x1, y1, x2, y2, score, cls], ground truth (M, 4) xyxy and (M,).

        All boxes are in the same pixels (normally the original image's, after ``scale_boxes``).
        ``image_id`` is any unique key (a path or an int); ``image_shape`` = (h, w) goes into the GT json.
        """
        if image_id in self._records:
            raise ValueError(f"image {image_id!r} was already added to this Evaluator")
        pred = _as_array(pred, "pred", 6)
        gt_boxes = _as_array(gt_boxes, "gt_boxes", 4)
        gt_classes = _as_array(gt_classes, "gt_classes", None).astype(np.int64).reshape(-1)
        if len(gt_classes) != len(gt_boxes):
            raise ValueError(f"image {image_id!r}: {len(gt_boxes)} gt boxes but {len(gt_classes)} gt classes")
        for what, cls in (("predicted", pred[:, 5]), ("ground-truth", gt_classes)):
            if len(cls) and (cls.min() < 0 or cls.max() >= self.nc):
                raise ValueError(f"image {image_id!r}: {what} class {int(cls.max())} outside 0..{self.nc - 1}")
        pred = pred[np.argsort(-pred[:, 4], kind="stable")]
        iou = pairwise_iou(pred[:, :4], gt_boxes)
        tp = match_greedy(within_class(iou, pred[:, 5].astype(np.int64), gt_classes), IOU_THRESHOLDS)
        update_confusion(self.confusion, pred, iou, gt_classes, self.confusion_conf, self.confusion_iou)
        shape = tuple(int(s) for s in image_shape[:2]) if image_shape is not None else None
        self._records[image_id] = _ImageRecord(pred, tp, gt_boxes, gt_classes, shape)

    def merge(self, other):
        """Fold in another Evaluator's images (e.g. gathered from other ranks)."""
        if other.names != self.names:
            raise ValueError("cannot merge Evaluators with different class names")
        for key, rec in other._records.items():
            if key in self._records:
                raise ValueError(f"image {key!r} is in both Evaluators")
            self._records[key] = rec
        self.confusion += other.confusion

    def compute(self):
        """Score everything added so far."""
        keys = self._ordered_keys()
        recs = [self._records[k] for k in keys]
        gt_counts = np.bincount(np.concatenate([r.gt_classes for r in recs] + [np.zeros(0, np.int64)]),
                                minlength=self.nc)
        scores = np.concatenate([r.pred[:, 4] for r in recs] + [np.zeros(0)])
        classes = np.concatenate([r.pred[:, 5] for r in recs] + [np.zeros(0)]).astype(np.int64)
        tp = np.concatenate([r.tp for r in recs] + [np.zeros((len(IOU_THRESHOLDS), 0), bool)], axis=1)
        return self._summarise(scores, classes, tp, gt_counts, len(recs))

    def save_coco_json(self, out_dir, pred_name="predictions.json", gt_name="ground_truth.json"):
        """Write the COCO results and ground-truth files for exactly what was scored; returns both paths."""
        keys = self._ordered_keys()
        ids = assign_image_ids(keys)
        recs = [self._records[k] for k in keys]
        image_ids = [ids[k] for k in keys]
        out_dir = Path(out_dir)
        pred_path = write_predictions_json(out_dir / pred_name, image_ids, [r.pred for r in recs])
        gt_path = write_gt_json(out_dir / gt_name, image_ids, [r.gt_boxes for r in recs],
                                [r.gt_classes for r in recs], self.names, [r.shape for r in recs],
                                [_file_name(k) for k in keys])
        return pred_path, gt_path

    def _ordered_keys(self):
        """Images in COCO id order: pycocotools ranks tied scores by image order, so we must too."""
        ids = assign_image_ids(self._records)
        return sorted(self._records, key=lambda k: ids[k])

    def _summarise(self, scores, classes, tp, gt_counts, n_images):
        n_thr, nc = len(IOU_THRESHOLDS), self.nc
        ap_table = np.full((n_thr, nc), np.nan)
        pr_precision = np.full((nc, len(curves.RECALL_THRESHOLDS)), np.nan)
        p_curve, r_curve = np.zeros((nc, len(curves.CONF_GRID))), np.zeros((nc, len(curves.CONF_GRID)))
        for k in np.flatnonzero(gt_counts):
            sel = np.flatnonzero(classes == k)
            sel = sel[np.argsort(-scores[sel], kind="stable")]
            q = curves.interpolated_precision(tp[:, sel], gt_counts[k])
            ap_table[:, k] = q.mean(1)
            pr_precision[k] = q[0]
            p_curve[k], r_curve[k] = curves.pr_vs_confidence(scores[sel], tp[0, sel], gt_counts[k])
        f1_curve = curves.f1_score(p_curve, r_curve)
        present = gt_counts > 0
        best = curves.best_f1_index(f1_curve[present])
        m = DetMetrics(names=self.names, ap=ap_table, gt_counts=gt_counts, pr_precision=pr_precision,
                       p_curve=p_curve, r_curve=r_curve, f1_curve=f1_curve, confusion=self.confusion.copy(),
                       n_images=n_images, best_conf=float(curves.CONF_GRID[best]))
        if present.any():
            m.map50, m.map75 = float(ap_table[0, present].mean()), float(ap_table[5, present].mean())
            m.map = float(ap_table[:, present].mean())
            m.precision, m.recall = float(p_curve[present, best].mean()), float(r_curve[present, best].mean())
        m.per_class = {
            self.names[k]: {"AP50": float(ap_table[0, k]), "AP50-95": float(ap_table[:, k].mean()),
                            "P": float(p_curve[k, best]), "R": float(r_curve[k, best]), "n": int(gt_counts[k])}
            for k in np.flatnonzero(present)
        }
        return m


def _as_array(x, what, width):
    """A float64 numpy array of shape (N, width); accepts tensors on any device and empty inputs."""
    if isinstance(x, torch.Tensor):
        x = x.detach().cpu().numpy()
    arr = np.asarray(x, dtype=np.float64)
    if width is None:
        return arr
    if arr.size == 0:
        return arr.reshape(0, width)
    if arr.ndim != 2 or arr.shape[1] != width:
        raise ValueError(f"{what} must have shape (N, {width}), got {arr.shape}")
    return arr


def _file_name(key):
    return Path(key).name if isinstance(key, (str, Path)) else None
