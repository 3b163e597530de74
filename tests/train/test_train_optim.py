"""Parameter groups, decay scaling, warm-up ramps, schedules and the EMA of the YOLOv8 recipe."""

import math

import pytest
import torch
import torch.nn as nn

from gnv2.train.ema import ModelEMA
from gnv2.train.optim import (SCRATCH_BACKBONE_LR, accumulation_steps, apply_one2one_settings, apply_warmup,
                              auto_recipe, backbone_gains, build_optimizer, build_scheduler, lr_lambda, nominal_steps,
                              param_groups, scaled_weight_decay, warmup_iters)
from gnv2.utils.errors import ConfigError, UserError


def small_net():
    return nn.Sequential(nn.Conv2d(3, 8, 3, bias=False), nn.BatchNorm2d(8), nn.Conv2d(8, 4, 1), nn.Flatten(),
                         nn.Linear(4, 2), nn.LayerNorm(2))


def test_groups_decay_only_conv_and_linear_weights():
    net = small_net()
    net[2].weight.requires_grad_(False)
    biases, decayed, other = param_groups(net)
    ids = lambda ps: {id(p) for p in ps}  # noqa: E731
    assert ids(decayed) == {id(net[0].weight), id(net[4].weight)}
    assert ids(biases) == {id(net[1].bias), id(net[2].bias), id(net[4].bias), id(net[5].bias)}
    assert ids(other) == {id(net[1].weight), id(net[5].weight)}
    opt = build_optimizer(net, "SGD", lr=0.01, momentum=0.937, weight_decay=5e-4)
    assert [g["weight_decay"] for g in opt.param_groups] == [0.0, 5e-4, 0.0]
    assert opt.defaults["nesterov"] and opt.defaults["momentum"] == 0.937
    adamw = build_optimizer(net, "AdamW", lr=0.001, momentum=0.9)
    assert isinstance(adamw, torch.optim.AdamW) and adamw.defaults["betas"] == (0.9, 0.999)
    with pytest.raises(ConfigError):
        build_optimizer(net, "Lion")


def test_nominal_batch_accumulation_and_decay_scaling():
    assert accumulation_steps(16, 64) == 4 and accumulation_steps(8, 64) == 8 and accumulation_steps(128, 64) == 1
    assert scaled_weight_decay(5e-4, 16, 64) == pytest.approx(5e-4)
    assert scaled_weight_decay(5e-4, 48, 64) == pytest.approx(5e-4 * 48 / 64)  # accumulate rounds to 1
    assert scaled_weight_decay(5e-4, 128, 64) == pytest.approx(1e-3)


def test_schedules_end_at_lrf():
    lin, cos = lr_lambda(10, 0.01), lr_lambda(10, 0.01, cosine=True)
    assert lin(0) == 1.0 and lin(10) == pytest.approx(0.01) and lin(5) == pytest.approx(0.505)
    assert cos(0) == pytest.approx(1.0) and cos(10) == pytest.approx(0.01) and cos(5) == pytest.approx(0.505)
    assert cos(2) > lin(2)  # cosine stays high longer early on


def test_warmup_ramps_bias_lr_down_and_momentum_up():
    hyp = dict(nbs=64, warmup_bias_lr=0.1, warmup_momentum=0.8, momentum=0.937)
    net = small_net()
    opt = build_optimizer(net, "SGD", lr=0.01, momentum=0.937)
    build_scheduler(opt, epochs=10, lrf=0.01)
    lf = lr_lambda(10, 0.01)
    n = warmup_iters(3, 20, 100, epochs=10)
    assert n == 100 and warmup_iters(3, 50, 100, epochs=10) == 150 and warmup_iters(0, 50, 100, epochs=10) == -1
    acc = apply_warmup(opt, 0, n, 0, lf, hyp, batch=16)
    assert acc == 1
    assert [g["lr"] for g in opt.param_groups] == [pytest.approx(0.1), 0.0, 0.0]
    assert all(g["momentum"] == pytest.approx(0.8) for g in opt.param_groups)
    acc = apply_warmup(opt, n, n, 2, lf, hyp, batch=16)
    assert acc == 4
    assert all(g["lr"] == pytest.approx(0.01 * lf(2)) for g in opt.param_groups)
    assert all(g["momentum"] == pytest.approx(0.937) for g in opt.param_groups)
    apply_warmup(opt, n // 2, n, 0, lf, hyp, batch=16)
    assert opt.param_groups[0]["lr"] == pytest.approx(0.055) and opt.param_groups[1]["lr"] == pytest.approx(0.005)


def test_ema_ramp_and_update_rule():
    torch.manual_seed(0)
    net = small_net()
    ema = ModelEMA(net, decay=0.9999, tau=2000)
    before = {k: v.clone() for k, v in ema.ema.state_dict().items()}
    with torch.no_grad():
        for p in net.parameters():
            p.add_(1.0)
        net[1].running_mean.add_(2.0)
    ema.update(net)
    d = 0.9999 * (1 - math.exp(-1 / 2000))
    for k, v in ema.ema.state_dict().items():
        if v.dtype.is_floating_point:
            torch.testing.assert_close(v, d * before[k] + (1 - d) * net.state_dict()[k])
    assert ema.ema.state_dict()["1.num_batches_tracked"].dtype == torch.long
    ema.updates = 20000
    assert ema.current_decay() == pytest.approx(0.9999 * (1 - math.exp(-10)))
    assert not any(p.requires_grad for p in ema.ema.parameters())


def test_warmup_never_reaches_into_the_final_epoch():
    assert warmup_iters(3, 8, 0, epochs=30) == 24  # 3 epochs of 8 batches
    assert warmup_iters(3, 8, 100, epochs=30) == 100  # the minimum, when the run is long enough
    assert warmup_iters(3, 8, 100, epochs=4) == 24  # the minimum would eat the run: stop before the last epoch
    assert warmup_iters(3, 8, 0, epochs=2) == 8 and warmup_iters(3, 8, 0, epochs=1) == -1


def test_optimizer_auto_picks_by_run_length_and_keeps_what_the_user_set():
    from gnv2.train.config import resolve_config

    cfg = resolve_config(epochs=30, batch=16)
    assert nominal_steps(128, 16, 64, 30) == 60
    chosen, reason = auto_recipe(cfg, set(), n_images=128, nc=1)
    assert chosen == {"optimizer": "AdamW", "lr0": 0.002, "momentum": 0.9, "warmup_bias_lr": 0.0, "nbs": 16,
                      "close_mosaic": 10, "o2o_anneal": 0.25, "o2o_cls_lr": 5.0, "o2o_detach": False}
    assert "60 nominal steps < short_run_steps 10000" in reason
    chosen, _ = auto_recipe(resolve_config(epochs=6, batch=16), {"lr0", "nbs"}, n_images=128, nc=2)
    assert chosen == {"optimizer": "AdamW", "momentum": 0.9, "warmup_bias_lr": 0.0, "close_mosaic": 3,
                      "o2o_anneal": 0.25, "o2o_cls_lr": 5.0, "o2o_detach": False}  # the user's lr0 and nbs stay;
    # mosaic for the first half at least
    long_run, reason = auto_recipe(cfg, set(), n_images=118_287, nc=80)  # COCO for 30 epochs: 55470 steps
    assert long_run == {"optimizer": "SGD"} and "55470 nominal steps >= short_run_steps" in reason
    assert auto_recipe(resolve_config(optimizer="SGD"), set(), 128, 1) == ({}, None)
    # from scratch (nothing to start from) a whole-backbone row learns at SCRATCH_BACKBONE_LR; lr0 is the same
    fine_tune, reason = auto_recipe(cfg, set(), n_images=128, nc=1)
    assert "backbone_lr" not in fine_tune and "from weights" in reason
    scratch, reason = auto_recipe(cfg, set(), n_images=128, nc=1, scratch=True)
    assert scratch == dict(fine_tune, backbone_lr=SCRATCH_BACKBONE_LR) and "from scratch" in reason
    assert "backbone_lr" not in auto_recipe(cfg, {"backbone_lr"}, 128, 1, scratch=True)[0]  # the user's stays
    assert auto_recipe(cfg, set(), 118_287, 80, scratch=True)[0] == {"optimizer": "SGD"}  # long runs: YOLOv8's


def test_backbone_lr_gains_the_whole_backbone_row_only():
    from gnv2.models import build_model
    from gnv2.train.config import resolve_config

    model = build_model("gnv2", nc=2)
    assert backbone_gains(model, resolve_config()) == []  # the default, 1.0
    gains = backbone_gains(model, resolve_config(backbone_lr=3.0))
    assert [(row.i, gain) for row, gain in gains] == [(0, 3.0)]  # GhostNetV2, not the CBAM / neck / head rows
    assert backbone_gains(build_model("yolov8n", nc=2), resolve_config(backbone_lr=3.0)) == []  # CSP rows: none
    opt = build_optimizer(model, "AdamW", 0.001, 0.9, 5e-4, gains)
    backbone = {id(p) for p in model.layers[0].parameters()}
    for group in opt.param_groups:
        inside = {id(p) in backbone for p in group["params"]}
        assert len(inside) <= 1  # a group is all backbone or none of it
        if inside == {True}:
            assert group["lr"] == pytest.approx(0.003)
    assert sum(len(g["params"]) for g in opt.param_groups) == len([p for p in model.parameters() if p.requires_grad])
    with pytest.raises(UserError, match="backbone.lr"):  # refused with the config, named as the flag or the key
        resolve_config(backbone_lr=0)


def test_yolov10_one_to_one_top_k_anneals_from_the_one_to_many_k_to_one():
    from gnv2.models import build_model
    from gnv2.train.config import resolve_config
    from gnv2.train.loss import build_loss

    model = build_model("yolov10n", nc=2)
    loss = build_loss(model, resolve_config(o2o_anneal=0.5))
    ks = [loss.set_epoch(e, 20) for e in range(20)]
    assert ks[0] == 10 and ks[5] == 6 and ks[9] == 2 and all(k == 1 for k in ks[10:])
    assert ks == sorted(ks, reverse=True) and loss.one2one.topk == 1 and loss.one2many.topk == 10
    fixed = build_loss(model, resolve_config())  # the reference's schedule: top-1 from the start
    assert [fixed.set_epoch(e, 20) for e in (0, 19)] == [1, 1]


def test_a_module_with_an_lr_gain_gets_its_own_groups_at_that_lr_through_schedule_and_warm_up():
    net = small_net()
    opt = build_optimizer(net, "AdamW", lr=0.01, momentum=0.9, weight_decay=5e-4, lr_gains=[(net[4], 5.0)])
    groups = [{id(p) for p in g["params"]} for g in opt.param_groups]
    assert groups[3:] == [{id(net[4].bias)}, {id(net[4].weight)}, set()]  # Linear: bias, decayed weight
    assert id(net[4].weight) not in groups[1] and id(net[4].bias) not in groups[0]  # each parameter once
    assert sum(map(len, groups)) == len(list(net.parameters()))
    assert [g["lr"] for g in opt.param_groups] == [0.01] * 3 + [0.05] * 3
    assert [g["weight_decay"] for g in opt.param_groups] == [0.0, 5e-4, 0.0] * 2
    sched = build_scheduler(opt, epochs=10, lrf=0.01)
    hyp = {"nbs": 16, "warmup_bias_lr": 0.1, "warmup_momentum": 0.8, "momentum": 0.9}
    apply_warmup(opt, 0, 10, 0, lr_lambda(10, 0.01), hyp, batch=16)
    assert [g["lr"] for g in opt.param_groups] == [0.1, 0.0, 0.0] * 2  # both bias groups start at the bias lr
    apply_warmup(opt, 10, 10, 1, lr_lambda(10, 0.01), hyp, batch=16)
    assert [g["lr"] for g in opt.param_groups] == pytest.approx([0.01 * 0.901] * 3 + [0.05 * 0.901] * 3)
    opt.step()  # no gradients: nothing moves, but the scheduler's step comes after one
    sched.step()
    assert opt.param_groups[4]["lr"] == pytest.approx(5 * opt.param_groups[1]["lr"])


def test_apply_one2one_settings_follow_the_config_and_touch_only_yolov10():
    from gnv2.models import build_model
    from gnv2.train.config import resolve_config

    v10 = build_model("yolov10n", nc=2)
    assert apply_one2one_settings(v10, resolve_config()) == [] and v10.head.detach_one2one  # the reference's
    gains = apply_one2one_settings(v10, resolve_config(o2o_cls_lr=5.0, o2o_detach=False))
    assert gains == [(v10.head.one2one_cv3, 5.0)] and not v10.head.detach_one2one
    for bad in (0.0, -1.0, float("nan")):  # refused with the config, before any data is read
        with pytest.raises(UserError, match="o2o.cls.lr"):  # named as the flag or the key
            resolve_config(o2o_cls_lr=bad)
    v8 = build_model("yolov8n", nc=2)
    assert apply_one2one_settings(v8, resolve_config(o2o_cls_lr=5.0, o2o_detach=False)) == []


def test_the_loss_is_built_with_what_optimizer_auto_chose(tiny_data, tmp_path, monkeypatch):
    """A short YOLOv10 run's loss anneals its one-to-one top-k as args.yaml records (optimizer auto's 0.25),
    not with the config's value before auto resolved it."""
    import yaml

    from gnv2.train import train
    from gnv2.train import trainer as trainer_module

    from tiny_recipe import TINY

    built, real_build_loss = [], trainer_module.build_loss
    monkeypatch.setattr(trainer_module, "build_loss",
                        lambda model, hyp: built.append(real_build_loss(model, hyp)) or built[-1])
    run = train("yolov10n", str(tiny_data), out=str(tmp_path), name="v10", **TINY)
    args = yaml.safe_load((run / "args.yaml").read_text())
    recorded = args["o2o_anneal"]
    assert recorded == 0.25 and built and all(loss.o2o_anneal == recorded for loss in built)
    assert args["o2o_cls_lr"] == 5.0 and args["o2o_detach"] is False  # the short-run one-to-one settings
