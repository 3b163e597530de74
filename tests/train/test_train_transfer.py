"""`train --weights W`: the tensors whose name and shape match are copied (rows paired per section), the
count is printed and recorded, and a grid can pass the same start to every row."""

import json

import pytest
import torch
import yaml
from reference_layout import write_reference_checkpoint
from tiny_recipe import TINY

from gnv2.ablate.api import parse_sets
from gnv2.ablate.grid import load_grid
from gnv2.ablate.plan import expand
from gnv2.cli import main
from gnv2.models import build_model
from gnv2.models.io import save_weights
from gnv2.train.config import resolve_config
from gnv2.train.ema import unwrap
from gnv2.train.trainer import Trainer
from gnv2.train.transfer import transfer_weights

HEAD_OFFSET = 5  # gnv2's head starts at row 5 (GhostNetV2, 3 Index rows, CBAM), YOLOv8s's at row 10


@pytest.fixture(scope="module")
def yolov8s_reference(tmp_path_factory):
    """A yolov8s in the reference's file layout (80 COCO-like classes), as users bring it."""
    torch.manual_seed(3)
    model = build_model("yolov8s")
    path = write_reference_checkpoint(model, tmp_path_factory.mktemp("v8s") / "yolov8s.pt")
    return path, {k: v.half() for k, v in model.state_dict().items()}  # the values the file holds


def test_train_weights_from_yolov8s_into_gnv2(yolov8s_reference, tiny_data, tmp_path, capsys):
    path, source = yolov8s_reference
    cfg = resolve_config(**dict(TINY, out=str(tmp_path), weights=str(path)))
    trainer = Trainer("gnv2", tiny_data, cfg)
    trainer.before_train()
    state = unwrap(trainer.model).state_dict()

    # the tensors the rule should carry: head row i of gnv2 <- head row i + 5 of YOLOv8s, same name and shape
    paired = {k: f"layers.{int(k.split('.')[1]) + HEAD_OFFSET}.{k.split('.', 2)[2]}" for k in state
              if int(k.split(".")[1]) >= HEAD_OFFSET}
    fits = {k: s for k, s in paired.items() if s in source and source[s].shape == state[k].shape
            and not k.startswith("layers.14.")}  # row 14 is SCDown in gnv2, Conv in YOLOv8s: not paired
    assert len(fits) == 178 and all(torch.equal(state[k], source[s].float()) for k, s in fits.items())
    head = [k for k in state if k.startswith("layers.17.")]
    cls_logits = {k for k in head if ".cv3." in k and ".2." in k.split("cv3.", 1)[1][:4]}
    assert len(cls_logits) == 6 and all((k in fits) == (k not in cls_logits) for k in head)  # 2 classes, not 80
    assert not any(k in fits for k in state if int(k.split(".")[1]) < HEAD_OFFSET)

    report = json.loads((trainer.run.dir / "transfer.json").read_text())
    assert report["transferred"] == len(fits) and report["tensors"] == len(state) == 780
    assert report["rows_from_scratch"] == [0, 4, 14]  # GhostNetV2, CBAM, SCDown
    assert 17 in report["rows_in_part"] and 13 not in report["rows_in_part"]  # C2f of row 13 sees the same widths
    out = capsys.readouterr().out
    assert (f"transferred {len(fits)} of 780 tensors, 3 layers from scratch (rows 0, 4, 14)") in out
    assert yaml.safe_load((trainer.run.dir / "args.yaml").read_text())["weights"] == str(path)


def test_same_model_new_classes_keeps_all_but_the_class_logits(tmp_path):
    torch.manual_seed(1)
    source = build_model("yolov8n", names=["a", "b", "c"])
    path = save_weights(source, tmp_path / "v8n.pt", half=False)
    target = build_model("yolov8n", names=["person"])
    report = transfer_weights(target, path)
    assert (report["transferred"], report["tensors"]) == (349, 355)
    assert report["rows_from_scratch"] == [] and report["rows_in_part"] == [22]
    got, want = target.state_dict(), source.state_dict()
    assert all(torch.equal(got[k], want[k]) for k in got if got[k].shape == want[k].shape)


def test_missing_weights_is_one_line_before_any_run_folder(tiny_data, tmp_path, capsys):
    code = main(["train", "--model", "yolov8n", "--data", str(tiny_data), "--weights", str(tmp_path / "no.pt"),
                 "--out", str(tmp_path / "runs"), "--epochs", "1", "--imgsz", "64"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "--weights" in err and "no.pt" in err
    assert not (tmp_path / "runs").exists()


def test_a_grid_passes_weights_to_every_row(tmp_path):
    grid = tmp_path / "grid.yaml"
    grid.write_text("tables:\n  - name: t\n    baseline: a\n    rows:\n      - {model: yolov8s, label: a}\n"
                    "      - {model: gnv2, label: b}\n")
    settings = parse_sets([f"weights={tmp_path / 'w.pt'}"])
    runs, _ = expand(load_grid(grid), 1, settings)
    assert [r.settings["weights"] for r in runs] == [str(tmp_path / "w.pt")] * 2
