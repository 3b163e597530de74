"""End-of-run report in the run folder: results.png, the best weights' PR curve, confusion matrix,
a labelled grid of validation predictions and metrics.json (what the ablation grid reads).

metrics.json holds the metrics of best.pt (and its epoch), the final epoch's, val mAP50 per epoch, the
best-F1 confidence saved with best.pt (``conf``) and, when ``patience`` ended the run, where it stopped
(``stopped_early``), so a reader never re-derives the best epoch from results.csv.
"""

import json

from gnv2.datasets.imageio import ImageDecodeError, read_image
from gnv2.eval.metrics import fitness
from gnv2.eval.plots import plot_prediction_grid, plot_results_csv, save_metric_plots
from gnv2.eval.validate import evaluate
from gnv2.models.io import read_checkpoint
from gnv2.runtime.loader import load_model
from gnv2.utils.fileio import atomic_write_text

FINAL_KEYS = ("mAP50", "mAP50-95", "P", "R", "fitness")  # results.csv columns of the final epoch


def write_final_report(run, names, val_loader, cfg, device, best=None, stopped_early=None):
    """Figures and metrics.json of best.pt (else last.pt).

    ``best`` = (metrics, records) when the final epoch's validation was the best one: then it is reused;
    otherwise best.pt is validated once more, keeping its per-image predictions for the grid.
    """
    if cfg["plots"] and run.csv.is_file():
        plot_results_csv(run.csv, run.dir / "results.png")
    weights = run.best if run.best.is_file() else run.last
    if val_loader is None or not weights.is_file():
        return None
    ckpt = read_checkpoint(weights)
    if best is not None:
        metrics, records = best
    else:
        model = load_model(weights).model
        records = []
        metrics = evaluate(model.to(device), val_loader, names, conf=cfg["conf"], iou=cfg["iou"],
                           max_det=cfg["max_det"], end2end=model.end2end, records=records)
    rows = run.rows()
    summary = dict(metrics.as_dict(), fitness=fitness(metrics), best_epoch=int(ckpt["epoch"]), weights=str(weights),
                   epochs_done=len(rows), curve=[_number(r.get("mAP50")) for r in rows],
                   final=dict(epoch=len(rows), **{k: _number(rows[-1].get(k)) for k in FINAL_KEYS}) if rows else None,
                   conf=ckpt.get("conf"), stopped_early=stopped_early)
    atomic_write_text(run.dir / "metrics.json", json.dumps(summary, indent=2))
    if cfg["plots"]:
        save_metric_plots(metrics, run.dir)
        shown = []
        for r in records[:16]:
            try:
                shown.append((read_image(r["path"]), r["pred"]))
            except ImageDecodeError:  # the file changed since validation read it: leave it out of the grid
                continue
        if shown:
            images, preds = zip(*shown)
            plot_prediction_grid(list(images), list(preds), names, run.dir / "val_predictions.jpg")
    print(f"best weights {weights} (epoch {summary['best_epoch']}):\n{metrics.table()}")
    return metrics


def _number(text):
    """A results.csv cell as a float; None where the epoch was not validated (an empty cell)."""
    return float(text) if text not in (None, "") else None
