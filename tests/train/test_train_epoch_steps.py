"""Every epoch ends with an optimizer step: 19 images at batch 8 are 3 batches an epoch, fewer than the 8 that
accumulation to nbs 64 waits for, so epochs used to pass with no step at all and torch warned
``lr_scheduler.step() before optimizer.step()`` (issue 21)."""

import torch

from gnv2.datasets.synth import generate
from gnv2.train import train
from gnv2.train import trainer as trainer_module


def test_19_images_batch_8_adamw_steps_every_epoch(tmp_path, monkeypatch, recwarn):
    data = generate(tmp_path / "data", n=24, imgsz=64, seed=2, val_fraction=0.2, workers=1)
    assert len(list((tmp_path / "data" / "images" / "train").iterdir())) == 19
    seen = {}
    real_build, real_step = trainer_module.Trainer._build_optimization, trainer_module.Trainer.optimizer_step

    def build(self, model):
        seen["trainer"], seen["before"] = self, {k: v.clone() for k, v in model.state_dict().items()}
        seen["steps"] = []
        return real_build(self, model)

    def step(self):
        seen["steps"].append(self.scheduler.last_epoch)  # the epoch the step belongs to
        return real_step(self)

    monkeypatch.setattr(trainer_module.Trainer, "_build_optimization", build)
    monkeypatch.setattr(trainer_module.Trainer, "optimizer_step", step)
    train("yolov8n", data, out=tmp_path / "runs", imgsz=64, batch=8, optimizer="AdamW", epochs=2,
          warmup_epochs=0, workers=0, close_mosaic=0, plots=False, conv_kernel="direct")
    trainer = seen["trainer"]
    assert trainer.nb == 3 and trainer.accumulate == 8  # fewer batches an epoch than one step accumulates
    assert not [w for w in recwarn if "lr_scheduler.step()" in str(w.message)]
    assert seen["steps"] == [0, 1]  # one step per epoch: its 3 accumulated batches
    after = trainer.model.state_dict()
    changed = [k for k, v in seen["before"].items() if v.is_floating_point() and not torch.equal(v, after[k])]
    assert any(k.endswith("conv.weight") for k in changed)
