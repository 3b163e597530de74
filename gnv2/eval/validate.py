"""One validation pass: predictor over a letterboxed loader, NMS (or top-k for end-to-end heads), COCO AP.

The same function serves epoch-end validation, ``gnv2 val`` (torch weights or an ONNX runner) and the
ablation grid, so every number in the grid is measured the same way. Boxes are compared in original
image pixels (predictions and ground truth both mapped back through ``ratio_pad``), which is also what
the COCO json files hold.
"""

import json
from pathlib import Path

import torch
import torch.nn as nn
from tqdm import tqdm

from gnv2.datasets import build_dataloader, load_data_config
from gnv2.eval.metrics import Evaluator, fitness
from gnv2.eval.plots import save_metric_plots
from gnv2.eval.run_figures import plot_val_batch
from gnv2.runtime.device import check_placement
from gnv2.runtime.loader import open_predictor
from gnv2.runtime.nms import postprocess
from gnv2.utils.boxes import scale_boxes
from gnv2.utils.checks import MAX_BATCH, check_count, check_device, check_fraction, check_out_dir
from gnv2.utils.defaults import load_defaults
from gnv2.utils.errors import ConfigError
from gnv2.utils.fileio import atomic_write_text


def _device_of(predictor, device):
    if device is not None:
        return torch.device(device)
    if isinstance(predictor, nn.Module):
        p = next(predictor.parameters(), None)
        return p.device if p is not None else torch.device("cpu")
    return torch.device("cpu")


def _float_images(images: torch.Tensor, device, half: bool, channels_last: bool = False) -> torch.Tensor:
    """The batch as [0, 1] floats; channels-last when asked (a torch model on the CPU: oneDNN's convs run
    16-30% faster on that layout at batch 16, 160-320 px, for yolov8n/s, yolov10n and GNV2 on an AMD EPYC;
    every activation follows the input's layout and the weights stay as they are, as in training)."""
    x = images.to(device, non_blocking=True)
    x = (x.half() if half else x.float()) / 255.0
    return x.contiguous(memory_format=torch.channels_last) if channels_last else x


@torch.no_grad()
def evaluate(
    predictor,
    dataloader,
    names,
    conf,
    iou,
    max_det,
    end2end=False,
    multi_label=True,
    device=None,
    half=False,
    progress=True,
    records=None,
    save_json_dir=None,
    loss_fn=None,
):
    """DetMetrics of ``predictor`` on ``dataloader`` (built with augment=False), decoded at conf/iou/max_det.

    ``predictor`` maps a float (B, 3, S, S) tensor in [0, 1] to (B, 4+nc, A); a torch model is put in
    eval mode. ``records``, when a list, receives one dict per image (path, orig_shape, pred
    (N, 6) and gt boxes/classes in original pixels) for prediction plots. ``save_json_dir`` writes
    predictions.json (COCO results) and ground_truth.json (COCO annotations) of exactly what was scored.
    ``loss_fn(raw, targets) -> (3,) losses`` with a predictor that returns (decoded, raw) gives
    ``metrics.loss``: the per-image mean of those losses over the split (training's validation losses).
    """
    if isinstance(predictor, nn.Module):
        predictor.eval()
    device = _device_of(predictor, device)
    channels_last = isinstance(predictor, nn.Module) and device.type == "cpu"
    evaluator = Evaluator(list(names))
    loss_sum, n_images = 0.0, 0
    bar = tqdm(dataloader, desc="val", leave=False, disable=not progress, dynamic_ncols=True)
    for batch in bar:
        preds = predictor(_float_images(batch["images"], device, half, channels_last))
        if isinstance(preds, (list, tuple)):
            if loss_fn is not None:
                loss_sum = loss_sum + loss_fn(preds[1], batch["targets"].to(device)) * len(batch["images"])
                n_images += len(batch["images"])
            preds = preds[0]
        dets = postprocess(preds.float(), conf=conf, iou=iou, max_det=max_det, multi_label=multi_label,
                           end2end=end2end)
        targets = batch["targets"]
        for i, det in enumerate(dets):
            rows = targets[targets[:, 0] == i]
            shape, ratio_pad = batch["orig_shapes"][i], batch["ratio_pad"][i]
            pred = scale_boxes(det.cpu(), ratio_pad, shape)
            gt_boxes = scale_boxes(rows[:, 2:6].double(), ratio_pad, shape).float()
            gt_classes = rows[:, 1].long()
            path = str(batch["paths"][i])
            evaluator.update(path, pred, gt_boxes, gt_classes, image_shape=shape)
            if records is not None:
                records.append(dict(path=path, orig_shape=tuple(shape), pred=pred, gt_boxes=gt_boxes,
                                    gt_classes=gt_classes))
    metrics = evaluator.compute()
    if n_images:
        metrics.loss = (loss_sum / n_images).numpy()
    if save_json_dir is not None:
        evaluator.save_coco_json(save_json_dir)
    return metrics


def validate_weights(weights, data, split="val", imgsz=None, batch=16, conf=None, iou=None, max_det=None,
                     device=None, workers=2, half=False, out="runs/val", save_json=False, plots=False,
                     save_metrics=False, progress=True):
    """What ``gnv2 val`` does: load, build the split's letterbox loader, evaluate, optionally write files.

    ``conf``, ``iou`` and ``max_det`` left at None are those of configs/train/default.yaml. Nothing is written
    unless asked: ``save_json`` (COCO predictions and ground truth), ``plots`` (P/R/F1/PR curves, both
    confusion matrices, val_batch0_labels.jpg / val_batch0_pred.jpg) and ``save_metrics`` (metrics.json), all
    into ``out`` (``gnv2 val`` passes its run folder and asks for plots and metrics).
    """
    recipe = load_defaults()
    conf = check_fraction(recipe["conf"] if conf is None else conf, "conf")
    iou = check_fraction(recipe["iou"] if iou is None else iou, "iou")
    max_det = check_count(recipe["max_det"] if max_det is None else max_det, "max_det", 1)
    batch, workers = check_count(batch, "batch", 1, MAX_BATCH), check_count(workers, "workers", 0)
    out = check_out_dir(out) if (save_json or plots or save_metrics) else Path(out)
    device = torch.device(check_device(device) or ("cuda" if torch.cuda.is_available() else "cpu"))
    if half and isinstance(weights, (str, Path)):  # FP16 is a .pt-on-CUDA option: refused elsewhere, as predict
        check_placement(weights, str(device), half=True)  # does, rather than scored in FP32 under its name
    data_cfg = load_data_config(data)
    predictor, names, size, end2end = open_predictor(weights, device, imgsz)
    if list(data_cfg["names"]) != names:
        raise ConfigError(f"{data_cfg['yaml_file']}: classes {list(data_cfg['names'])} differ from the "
                          f"weights' classes {names} ({weights})")
    images = data_cfg.get(split)
    if not images:
        raise ConfigError(f"{data_cfg['yaml_file']}: no '{split}' split")
    size = int(size)  # the deploy card's (gnv2.runtime.loader.open_predictor)
    loader = build_dataloader(images, names, size, batch, augment=False, hyp={}, workers=workers, shuffle=False)
    half = bool(half and device.type == "cuda" and isinstance(predictor, nn.Module))
    if half:
        predictor = predictor.half()
    records = [] if plots else None
    metrics = evaluate(predictor, loader, names, conf=conf, iou=iou, max_det=max_det, end2end=end2end,
                       device=device, half=half, progress=progress, records=records,
                       save_json_dir=out if save_json else None)
    if plots:
        save_metric_plots(metrics, out)
        plot_val_batch(records, names, out, batch)
    if save_metrics:
        settings = dict(weights=str(weights), data=str(data), split=split, imgsz=size, conf=conf, iou=iou,
                        max_det=max_det, n_images=metrics.n_images)
        atomic_write_text(out / "metrics.json", json.dumps(dict(metrics.as_dict(), fitness=fitness(metrics),
                                                                **settings), indent=2))
    return metrics
