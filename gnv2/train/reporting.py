"""What a run tells its user: the start-up lines (versions, device, model summary), the figures of what it
trained on (labels.jpg, train_batch0..2.jpg) and the end-of-run report in the run folder: results.png, the
best weights' P/R/F1/PR curves and confusion matrices, the first validation batch (labels and predictions)
and metrics.json (what the ablation grid reads).

metrics.json holds the metrics of best.pt (and its epoch), the final epoch's, val mAP50 per epoch, the
best-F1 confidence saved with best.pt (``conf``) and, when ``patience`` ended the run, where it stopped
(``stopped_early``), so a reader never re-derives the best epoch from results.csv.
"""

import copy
import json

import torch
from tqdm import tqdm

import gnv2
from gnv2.eval.metrics import fitness
from gnv2.eval.plots import plot_results_csv, save_metric_plots
from gnv2.eval.run_figures import plot_batch_labels, plot_labels, plot_val_batch
from gnv2.eval.validate import evaluate
from gnv2.models.io import read_checkpoint
from gnv2.models.profile import count_gflops, count_params
from gnv2.runtime.loader import load_model
from gnv2.train.records import METRIC_COLUMNS
from gnv2.utils.cpu import cpu_model
from gnv2.utils.fileio import atomic_write_text

FINAL_KEYS = dict(METRIC_COLUMNS, fitness="fitness")  # metrics.json's 'final' key -> its results.csv column
TRAIN_BATCH_FIGURES = 3  # train_batch0..2.jpg


def model_summary(model, imgsz) -> dict:
    """Layers (modules), parameters, trainable ones (gradients) and GFLOPs of one imgsz x imgsz image
    (counted on a CPU copy: the counter feeds a CPU tensor)."""
    on_cpu = all(p.device.type == "cpu" for p in model.parameters())
    return {"layers": len(list(model.modules())), "params": count_params(model),
            "gradients": sum(p.numel() for p in model.parameters() if p.requires_grad),
            "gflops": count_gflops(model if on_cpu else copy.deepcopy(model).cpu(), imgsz)}


def describe_device(device) -> str:
    device = torch.device(device)
    if device.type == "cuda":
        return f"{device} ({torch.cuda.get_device_name(device)})"
    return f"{device} ({cpu_model()}, {torch.get_num_threads()} threads)"


def print_start_up(model, name, device, imgsz):
    """The reference's first lines: versions and device, then '<model> summary: N layers, P parameters,
    G gradients, F GFLOPs' (GFLOPs at the training size, counted as `gnv2 profile` counts them)."""
    s = model_summary(model, imgsz)
    tqdm.write(f"gnv2 {gnv2.__version__}, torch {torch.__version__}, device {describe_device(device)}")
    tqdm.write(f"{name} summary: {s['layers']:,} layers, {s['params']:,} parameters, {s['gradients']:,} gradients, "
               f"{s['gflops']:.3g} GFLOPs at {imgsz} px")
    return s


def plot_labels_figure(run, cfg, dataset, names):
    """labels.jpg of the training split (rank 0, with plots on)."""
    if cfg["plots"] and run.enabled:
        plot_labels(dataset.labels, names, run.dir / "labels.jpg")


def plot_train_batch(run, cfg, batch, names, epoch, i):
    """train_batch0..2.jpg: the first batches of the first epoch, as augmented, with their boxes."""
    if cfg["plots"] and run.enabled and epoch == 0 and i < TRAIN_BATCH_FIGURES:
        plot_batch_labels(batch["images"], batch["targets"], names, run.dir / f"train_batch{i}.jpg")


def write_final_report(run, names, val_loader, cfg, device, best=None, stopped_early=None):
    """Figures and metrics.json of best.pt (else last.pt).

    ``best`` = (metrics, records) when the final epoch's validation was the best one: then it is reused;
    otherwise best.pt is validated once more, keeping its per-image predictions for the batch figures.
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
                   epochs_done=len(rows), curve=[_number(r.get(METRIC_COLUMNS["mAP50"])) for r in rows],
                   final=dict(epoch=len(rows), **{k: _number(rows[-1].get(c)) for k, c in FINAL_KEYS.items()})
                   if rows else None, conf=ckpt.get("conf"), stopped_early=stopped_early)
    atomic_write_text(run.dir / "metrics.json", json.dumps(summary, indent=2))
    if cfg["plots"]:
        save_metric_plots(metrics, run.dir)
        plot_val_batch(records or [], names, run.dir, val_loader.batch_size)
    print(f"best weights {weights} (epoch {summary['best_epoch']}):\n{metrics.table()}")
    return metrics


def _number(text):
    """A results.csv cell as a float; None where the epoch was not validated (an empty cell)."""
    return float(text) if text not in (None, "") else None
