"""The training loop, readable top to bottom: setup, then per epoch (iterations, validation, saving).

    fit()
      before_train()        model, data, loss, optimizer, schedule, EMA, resume
      for epoch:
        train_epoch()       warm-up, forward (AMP on CUDA), loss, backward, accumulate, step, EMA
        after_epoch()       validate EMA, results.csv row, last.pt / best.pt
      after_train()         final plots, strip checkpoints
"""

import json
import os
import random
import time
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from gnv2.datasets import build_dataloader, load_data_config
from gnv2.eval.metrics import fitness, is_new_best
from gnv2.eval.validate import evaluate
from gnv2.models.io import read_checkpoint
from gnv2.models.zoo import model_from_config
from gnv2.train import checkpoint as ckpt_io
from gnv2.train import ddp
from gnv2.train.amp import autocast, float_predictions, train_precision
from gnv2.train.amp import describe as describe_precision
from gnv2.train.amp import prepare as prepare_precision
from gnv2.train.config import resolved_paths
from gnv2.train.early_stop import EarlyStop
from gnv2.train.ema import ModelEMA, unwrap
from gnv2.train.distill import build_distiller
from gnv2.train.freeze import describe_freeze, freeze_layers
from gnv2.train.loss import build_loss
from gnv2.train.kernel_choice import apply_kernels, describe, kernel_set, use_layout_views
from gnv2.train.row_view import describe_row_view
from gnv2.train.wide_batchnorm import describe_wide
from gnv2.train.optim import (accumulation_steps, apply_one2one_settings, apply_warmup, auto_recipe, backbone_gains,
                              build_optimizer, build_scheduler, lr_lambda, scaled_weight_decay, warmup_iters)
from gnv2.train.records import LOSS_NAMES, RunFolder, epoch_row, next_run_dir
from gnv2.train.reporting import plot_labels_figure, plot_train_batch, print_start_up, write_final_report
from gnv2.train.transfer import start_model, starts_trained, transfer_into
from gnv2.train.val_loss import PredictWithMaps, batch_loss
from gnv2.utils.errors import ConfigError, UserError


class NonFiniteLossError(UserError):
    """The loss became NaN/inf: usually a broken label or a learning rate that is too high."""


def init_seeds(seed: int, deterministic: bool):
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)
    if deterministic and torch.cuda.is_available():
        torch.backends.cudnn.deterministic = True
        torch.backends.cudnn.benchmark = False


def note_thread_change(threads):
    """CPU kernels split their sums by the thread count, so a run resumed with another count than it trained
    with is the same recipe but not the same bits as an uninterrupted one: say so, and how to match."""
    if isinstance(threads, int) and threads != torch.get_num_threads():
        tqdm.write(f"note: this run trained with {threads} CPU threads and resumes with {torch.get_num_threads()}; "
                   f"its last bits will differ from an uninterrupted run's (OMP_NUM_THREADS={threads} matches it)")


class Trainer:
    def __init__(self, model, data, cfg: dict, resume_from=None, given=(), located=None):
        self.cfg = dict(cfg, model=model if isinstance(model, str) else getattr(model, "model_name", "model"),
                        data=str(data))
        self.located = dict(located or {})  # a resumed run's recorded paths as found from here (locate_recorded)
        self.resolved = resolved_paths(dict(self.cfg, **self.located))  # recorded beside the typed paths
        self.model_arg = model
        self.resume_from = resume_from
        self.given = set(given)  # keys the user set: optimizer auto leaves them as they are
        self.dist = ddp.env_info()
        self.device = ddp.select_device(self.cfg["device"], self.dist)
        self.cuda = self.device.type == "cuda"
        self._stepped = False  # an optimizer step happened since the last save check
        self.final_best = None  # (metrics, records) when the last epoch was also the best
        self.opened_group = False  # this trainer opened torchrun's process group (and so closes it)

    # ------------------------------------------------------------------ setup
    def before_train(self):
        self.opened_group = ddp.init_distributed(self.dist, self.device)
        init_seeds(self.cfg["seed"] + self.dist.rank, self.cfg["deterministic"])
        data = load_data_config(self._path("data"))
        if not data.get("val"):
            raise ConfigError(f"{data.get('yaml_file', self.cfg['data'])}: no 'val' split to validate on")
        self.names = list(data["names"])
        resumed = read_checkpoint(self.resume_from) if self.resume_from else None
        if resumed and self.dist.is_main:
            note_thread_change(resumed["config"].get("threads"))
        model = self._build_model(resumed)
        if self.dist.is_main:  # versions, device, 'summary: N layers, P parameters, G gradients, F GFLOPs'
            print_start_up(model, self.cfg["model"], self.device, self.cfg["imgsz"])
            frozen = describe_freeze(*self.frozen)
            if frozen:
                tqdm.write(frozen)
        self.distiller = build_distiller(self.cfg, model, self.names, self.device, self._path("teacher"))  # --teacher
        self._build_loaders(data)
        self._resolve_auto_settings(model)
        self.loss_fn = build_loss(model, self.cfg).to(self.device)  # after optimizer auto: its o2o_anneal
        prepare_precision(model, self.precision, self.cfg["bf16_norm"])  # BF16: FP32 BatchNorm, strided grouped convs
        self._open_run_folder(resumed)
        if not resumed:
            plot_labels_figure(self.run, self.cfg, self.train_loader.dataset, self.names)  # labels.jpg
        if self.cfg["weights"] and not resumed:  # start from another model's tensors (gnv2.train.transfer)
            transfer_into(model, self.cfg["weights"], self.run)
        self._build_optimization(model)
        self.start_epoch, self.start_iter, self.best_fitness, self.opt_steps = 0, 0, 0.0, 0
        self.partial, self.early_stop, self.deploy_conf = None, EarlyStop(self.cfg["patience"]), None
        if resumed:
            self._restore(model, resumed)
        self.model = ddp.wrap_model(model, self.dist, self.device, self.cfg["sync_bn"] and self.cuda)
        self.nb = len(self.train_loader)
        self.n_warmup = warmup_iters(self.cfg["warmup_epochs"], self.nb, self.cfg["warmup_min_iters"],
                                     self.cfg["epochs"])
        self.last_opt_step = self.start_epoch * self.nb + self.start_iter - 1

    def _path(self, key):
        """A recorded path as this run reads it: where a resumed run found it, else as typed."""
        return self.located.get(key, self.cfg[key])

    def _record(self, **extra) -> dict:
        """What args.yaml and the checkpoints record: the settings, every path also resolved, the thread count."""
        return dict(self.cfg, resolved=self.resolved, threads=torch.get_num_threads(), precision=self.precision, **extra)

    def _build_model(self, resumed):
        torch.manual_seed(self.cfg["seed"])  # same initial weights on every rank
        if resumed:
            model = model_from_config(json.loads(resumed["model_cfg"]), names=self.names,
                                      model_name=resumed.get("model_name"))
        else:
            # a .pt of other classes than the data's comes back rebuilt for them, itself the weights to transfer
            model, self.cfg["weights"] = start_model(self.model_arg, self.names, self.cfg["weights"])
        # no trained tensors to start from: not a module or a .pt, nothing to transfer (optimizer auto's lr0)
        self.from_scratch = not (resumed or starts_trained(self.model_arg, self.cfg["weights"]))
        model = model.to(self.device).train()
        self.frozen = freeze_layers(model, self.cfg["freeze"])  # before the optimizer: it takes what has a gradient
        if self.cuda and self.cfg["channels_last"]:
            model = model.to(memory_format=torch.channels_last)
        return model

    def _resolve_auto_settings(self, model):
        """``optimizer: auto`` becomes what it chose, so that args.yaml, the checkpoints and a resumed run hold
        the concrete settings; the conv kernels are the set the config names (a resumed run's recorded one),
        never one picked by timing (gnv2.train.kernel_choice). Both are printed."""
        chosen, reason = auto_recipe(self.cfg, self.given, len(self.train_loader.dataset), len(self.names),
                                     scratch=self.from_scratch)
        self.cfg.update(chosen)
        self.cfg["conv_kernel"] = kernel_set(self.cfg["conv_kernel"], self.device.type)
        counts = apply_kernels(model, self.cfg["conv_kernel"])
        wide_norms, row_views = use_layout_views(model)  # layout facts of each map, not choices
        self.precision = train_precision(self.cfg["amp"], self.device.type)  # gnv2.train.amp: a CPU fact
        if self.dist.is_main:
            if reason:
                tqdm.write(f"optimizer auto: {reason}")
            tqdm.write(describe(self.cfg["conv_kernel"], counts))
            tqdm.write(describe_wide(wide_norms, self.device.type))
            tqdm.write(describe_row_view(row_views, self.device.type))
            tqdm.write(describe_precision(self.precision, self.cfg["amp"], self.device.type, self.cfg["bf16_norm"]))

    def _open_run_folder(self, resumed):
        """Rank 0 picks the folder (a resumed run keeps its own) and tells the others."""
        run_dir = Path(self.resume_from).parent.parent if resumed else None
        if run_dir is None and self.dist.is_main:
            run_dir = next_run_dir(self.cfg["out"], self.cfg["name"], self.cfg["exist_ok"])
        self.run = RunFolder(ddp.broadcast_object(str(run_dir), self.dist), enabled=self.dist.is_main)
        if not resumed:  # a fresh run into an existing folder (exist_ok) keeps none of the old run's records
            self.run.start_fresh()
        self.run.write_args(self._record())

    def _build_loaders(self, data):
        cfg, world = self.cfg, self.dist.world_size
        self.batch = max(cfg["batch"] // world, 1)
        workers = min(cfg["workers"], max((os.cpu_count() or 1) // world, 1))
        common = dict(hyp=cfg, workers=workers, seed=cfg["seed"], cache_dir=self._path("cache_dir"), cache=cfg["cache"])
        self.train_loader = build_dataloader(data["train"], self.names, cfg["imgsz"], self.batch, augment=True,
                                             shuffle=True, rank=self.dist.rank, world_size=world,
                                             fraction=cfg["fraction"], **common)
        train_set = self.train_loader.dataset
        if cfg["fraction"] < 1 and self.dist.is_main:
            tqdm.write(f"fraction {cfg['fraction']:g}: training on the first {len(train_set)} of {train_set.available} "
                       f"images (validation on all of its split)")
        self.val_loader = None
        if self.dist.is_main:  # only rank 0 validates
            self.val_loader = build_dataloader(data["val"], self.names, cfg["imgsz"], self.batch * 2,
                                               augment=False, shuffle=False, **common)
            cached = [f"{len(loader.dataset)} {split}" for split, loader in (("train", self.train_loader),
                      ("val", self.val_loader)) if loader.dataset.images is not None]
            if cached:
                tqdm.write(f"cache {cfg['cache']}: decoded images held in RAM ({', '.join(cached)})")

    def _build_optimization(self, model):
        cfg = self.cfg
        self.accumulate = accumulation_steps(cfg["batch"], cfg["nbs"])
        wd = scaled_weight_decay(cfg["weight_decay"], cfg["batch"], cfg["nbs"])
        gains = apply_one2one_settings(model, cfg)  # YOLOv10: o2o_detach on the head, o2o_cls_lr's group gain
        gains += backbone_gains(model, cfg)  # GhostNetV2 / EfficientNet / VanillaNet / timm rows: backbone_lr
        self.optimizer = build_optimizer(model, cfg["optimizer"], cfg["lr0"], cfg["momentum"], wd, gains)
        self.lf = lr_lambda(cfg["epochs"], cfg["lrf"], cfg["cos_lr"])
        self.scheduler = build_scheduler(self.optimizer, cfg["epochs"], cfg["lrf"], cfg["cos_lr"])
        self.scaler = torch.amp.GradScaler("cuda", enabled=self.cuda and cfg["amp"])
        self.ema = ModelEMA(model, cfg["ema_decay"], cfg["ema_tau"]) if self.dist.is_main else None

    def _restore(self, model, ck):
        """Continue a killed run: weights, optimizer, schedule, EMA, counters and RNG streams."""
        model.load_state_dict(ck["train_model"])
        self.optimizer.load_state_dict(ck["optimizer"])
        if ck.get("scheduler"):
            self.scheduler.load_state_dict(ck["scheduler"])
        if self.ema is not None:
            self.ema.load_state_dict({k: v.float() if v.is_floating_point() else v for k, v in ck["model"].items()},
                                     ck.get("ema_updates", 0))
        self.start_epoch, self.start_iter = ck["epoch"], ck.get("iteration", 0)
        self.best_fitness, self.opt_steps = ck.get("best_fitness", 0.0), ck.get("opt_steps", 0)
        self.partial = ck.get("partial")
        self.early_stop.load(ck.get("early_stop"), ck["epoch"])
        self.deploy_conf = ck.get("conf")
        if self.distiller is not None:
            self.distiller.load(ck.get("distill"))  # the feature adapters continue where they were
        ckpt_io.restore_rng_state(ck["rng"])
        self.run.truncate(self.start_epoch)
        if self.run.enabled:  # temp files of a write the kill interrupted (never under a final name)
            for stale in self.run.last.parent.glob(".*.tmp"):
                stale.unlink()

    # ------------------------------------------------------------------ loop
    def fit(self) -> Path:
        try:
            self.before_train()
            for epoch in range(self.start_epoch, self.cfg["epochs"]):
                losses, seconds = self.train_epoch(epoch)
                if self.after_epoch(epoch, losses, seconds):
                    break
            self.after_train()
        finally:
            if self.opened_group:
                ddp.cleanup()
        return self.run.dir

    def _set_epoch(self, epoch, skip_batches=0):
        """Epoch order/augmentation seeds, mosaic off for the last close_mosaic epochs, mid-epoch skip."""
        dataset = self.train_loader.dataset
        if epoch >= self.cfg["epochs"] - self.cfg["close_mosaic"]:
            dataset.close_mosaic()
        dataset.set_epoch(epoch, skip=skip_batches * self.batch)
        if hasattr(self.loss_fn, "set_epoch"):  # YOLOv10's one-to-one top-k schedule (o2o_anneal)
            self.loss_fn.set_epoch(epoch, self.cfg["epochs"])

    def train_epoch(self, epoch):
        self.model.train()
        start_iter, self.start_iter = self.start_iter, 0
        self._set_epoch(epoch, start_iter)
        loss_sum, count, elapsed = torch.zeros(3), 0, 0.0
        if start_iter and self.partial:  # resumed mid-epoch: carry the running mean and time
            loss_sum, count, elapsed = self.partial["loss_sum"], self.partial["count"], self.partial["elapsed"]
        t0 = time.time() - elapsed
        bar = tqdm(enumerate(self.train_loader, start=start_iter), total=self.nb, initial=start_iter,
                   desc=f"epoch {epoch + 1}/{self.cfg['epochs']}", disable=not self.dist.is_main, dynamic_ncols=True)
        for i, batch in bar:
            parts = self.train_step(batch, epoch, i)
            plot_train_batch(self.run, self.cfg, batch, self.names, epoch, i)  # train_batch0..2.jpg
            loss_sum += parts
            count += 1
            mean = loss_sum / count
            bar.set_postfix_str(" ".join(f"{n} {v:.3f}" for n, v in zip(LOSS_NAMES, mean))
                                + f" n {len(batch['targets'])} {self.cfg['imgsz']}px")
            if self._due_for_save():
                self.save_last(epoch, i + 1, partial=dict(loss_sum=loss_sum.clone(), count=count,
                                                           elapsed=time.time() - t0))
        bar.close()
        end = (epoch + 1) * self.nb - 1
        if self.last_opt_step < end:  # step on what the epoch accumulated: no epoch passes without a step
            self.optimizer_step()     # (fewer batches than nbs/batch), and resume's epoch start holds
            self.last_opt_step, self._stepped = end, False  # epoch end saves last.pt anyway
        return (loss_sum / max(count, 1)), time.time() - t0

    def train_step(self, batch, epoch, i):
        ni = i + self.nb * epoch
        accumulate = self.accumulate
        if ni <= self.n_warmup:
            accumulate = apply_warmup(self.optimizer, ni, self.n_warmup, epoch, self.lf, self.cfg, self.cfg["batch"])
        images = batch["images"].to(self.device, non_blocking=True).float() / 255.0
        if self.cfg["channels_last"]:  # on the CPU the batch alone: every activation follows (gnv2.train.amp)
            images = images.contiguous(memory_format=torch.channels_last)
        with autocast(self.precision, self.device.type):  # FP16 on CUDA, BF16 on a native-BF16 CPU (amp: true)
            preds = self.model(images)
        preds = float_predictions(preds)  # the loss and the distiller both in FP32 (BF16 autocast on the CPU)
        loss, parts = self.loss_fn(preds, batch["targets"].to(self.device))
        if self.distiller is not None:  # frozen teacher, held here and never inside the student
            loss = loss + self.distiller(images, preds)
        parts = ddp.all_reduce_mean(parts, self.dist).cpu()
        if not bool(torch.isfinite(parts).all()):
            files = ", ".join(str(p) for p in batch["paths"])
            values = ", ".join(f"{n}={v:.4g}" for n, v in zip(LOSS_NAMES, parts))
            raise NonFiniteLossError(f"non-finite loss at epoch {epoch + 1}, batch {i} ({values}); batch files: "
                                     f"{files}. Check these labels or lower lr0.")
        self.scaler.scale(loss * self.dist.world_size).backward()
        if ni - self.last_opt_step >= accumulate:
            self.optimizer_step()
            self.last_opt_step = ni
        return parts

    def optimizer_step(self):
        self.scaler.unscale_(self.optimizer)
        torch.nn.utils.clip_grad_norm_(self.model.parameters(), max_norm=self.cfg["grad_clip"], foreach=True)
        self.scaler.step(self.optimizer)
        self.scaler.update()
        self.optimizer.zero_grad(set_to_none=True)
        if self.ema is not None:
            self.ema.update(self.model)
        if self.distiller is not None:
            self.distiller.step(self.dist)
        self.opt_steps += 1
        self._stepped = True

    def _due_for_save(self):
        """Mid-epoch last.pt right after every save_period_iters-th optimizer step (grads are zero then)."""
        period = self.cfg["save_period_iters"]
        due = period > 0 and getattr(self, "_stepped", False) and self.opt_steps % period == 0
        self._stepped = False
        return due

    # ------------------------------------------------------------------ epoch end
    def after_epoch(self, epoch, losses, seconds):
        """Validate, record, save; True when ``patience`` ends the run here (on every rank)."""
        lrs = [g["lr"] for g in self.optimizer.param_groups]
        self.scheduler.step()
        stop = False
        if self.dist.is_main:
            final = epoch + 1 == self.cfg["epochs"]
            self.final_records = [] if final else None  # the final pass also feeds the report's plots
            t = time.time()
            metrics = self.validate(self.final_records) if (self.cfg["val"] or final) else None
            fit = fitness(metrics) if metrics is not None else 0.0
            is_best = metrics is not None and is_new_best(fit, self.best_fitness)
            self.best_fitness = max(self.best_fitness, fit) if metrics is not None else self.best_fitness
            row = epoch_row(epoch + 1, losses, lrs, metrics, fit, seconds, time.time() - t)
            self.run.append(row)
            if self.distiller is not None:
                self.distiller.end_epoch(epoch, self.run.dir)
            if metrics is not None:
                tqdm.write(f"epoch {epoch + 1}: P {metrics.precision:.3f} R {metrics.recall:.3f} "
                           f"mAP50 {metrics.map50:.3f} mAP50-95 {metrics.map:.3f}")
                self.deploy_conf = metrics.deploy_conf  # best.pt keeps its epoch's, last.pt the latest
                stop = self.early_stop.step(epoch + 1, is_best) and not final
            ck = self.save_last(epoch + 1, 0, metrics=row)
            if is_best:
                ckpt_io.save_checkpoint(ck, self.run.best)
            if final and is_best:
                self.final_best = (metrics, self.final_records)
            if stop:
                tqdm.write(self.early_stop.message())
        ddp.barrier(self.dist)
        return ddp.broadcast_object(stop, self.dist)

    def validate(self, records=None):
        """Metrics of the EMA weights, with the training loss on the validation batches (``metrics.loss``)."""
        return evaluate(PredictWithMaps(self.ema.ema), self.val_loader, self.names, conf=self.cfg["conf"],
                        iou=self.cfg["iou"], max_det=self.cfg["max_det"], end2end=unwrap(self.model).end2end,
                        device=self.device, records=records, loss_fn=batch_loss(self.loss_fn))

    def save_last(self, epoch, iteration, metrics=None, partial=None):
        """Write last.pt (rank 0); ``epoch`` finished epochs, ``iteration`` batches done in the next one."""
        if not self.dist.is_main:
            return None
        ck = ckpt_io.build_checkpoint(self.ema.ema, model=unwrap(self.model), optimizer=self.optimizer,
                                      scheduler=self.scheduler, ema_updates=self.ema.updates, epoch=epoch,
                                      iteration=iteration, best_fitness=self.best_fitness, config=self._record(),
                                      metrics=metrics)
        ck.update(opt_steps=self.opt_steps, partial=partial, early_stop=self.early_stop.state(), conf=self.deploy_conf,
                  distill=self.distiller.state() if self.distiller is not None else None)
        ckpt_io.save_checkpoint(ck, self.run.last)
        return ck

    def after_train(self):
        if self.dist.is_main:
            if self.early_stop.record():
                self.run.write_args(self._record(stopped_early=self.early_stop.record()))
            write_final_report(self.run, self.names, self.val_loader, self.cfg, self.device,
                               best=self.final_best, stopped_early=self.early_stop.record())
            for path in (self.run.best, self.run.last):
                if path.is_file():
                    ckpt_io.strip_checkpoint(path)
        ddp.barrier(self.dist)
