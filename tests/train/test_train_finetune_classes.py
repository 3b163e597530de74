"""`train model=X.pt` with X of other classes than the data's (the reference user's `model=yolov8s.pt`):
X's own architecture is built for the data's classes and names, every tensor of X whose name and shape
match is transferred (the count printed, transfer.json kept), and the run trains; X of the data's class
count is trained as it is. Other readers of a model (val) still refuse other classes."""

import json

import pytest
import torch
import yaml
from reference_layout import write_reference_checkpoint

from gnv2.cli import main
from gnv2.datasets.synth import NAMES, generate
from gnv2.models import build_model
from gnv2.models.io import read_checkpoint, save_weights
from gnv2.train.transfer import start_model, transfer_weights

TINY_ARGS = ["epochs=1", "imgsz=64", "batch=2", "nbs=2", "workers=0", "warmup_epochs=0", "close_mosaic=0",
             "plots=false", "conv_kernel=direct"]


@pytest.fixture(scope="module")
def barn(tmp_path_factory):
    """6 synthetic barn images at 64 px, 2 classes (person, cow)."""
    return generate(tmp_path_factory.mktemp("barn") / "data", n=6, imgsz=64, seed=4, workers=1)


@pytest.fixture(scope="module")
def coco_yolov8n(tmp_path_factory):
    """A yolov8n of 80 classes as the reference saves it (FP16), and the tensors the file holds."""
    torch.manual_seed(7)
    model = build_model("yolov8n")
    path = write_reference_checkpoint(model, tmp_path_factory.mktemp("ref") / "yolov8n.pt")
    return path, {k: v.half().float() if v.is_floating_point() else v for k, v in model.state_dict().items()}


@pytest.fixture(scope="module")
def target():
    """A 2-class yolov8n's state dict: the names and shapes the fine-tuned model has."""
    return build_model("yolov8n", names=list(NAMES)).state_dict()


def matching_keys(target, source_state):
    """The keys of ``target`` whose shape the 80-class source has: what the transfer must copy."""
    return [k for k, v in target.items() if k in source_state and source_state[k].shape == v.shape]


def train_from(model_args, data, out, capsys):
    code = main(["train", *model_args, f"data={data}", f"out={out}", "name=ft", *TINY_ARGS])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    return out / "ft", captured.out


def assert_trained_for_the_data(run, path, n_fit, n_all):
    report = json.loads((run / "transfer.json").read_text())
    assert (report["transferred"], report["tensors"], report["source_nc"], report["nc"]) == (n_fit, n_all, 80, 2)
    assert report["weights"] == str(path) and report["rows_in_part"] == [22] and report["rows_from_scratch"] == []
    args = yaml.safe_load((run / "args.yaml").read_text())
    assert args["weights"] == str(path)
    assert (args["optimizer"], args["lr0"], args["backbone_lr"]) == ("AdamW", 0.001667, 1.0)  # from weights
    for name in ("best.pt", "last.pt"):
        ckpt = read_checkpoint(run / "weights" / name)
        assert json.loads(ckpt["model_cfg"])["nc"] == 2 and list(ckpt["names"]) == list(NAMES)
        assert ckpt["model"]["layers.22.cv3.0.2.weight"].shape[0] == 2  # the class logits: 2 rows, not 80


def test_reference_checkpoint_of_80_classes_fine_tunes_onto_2(coco_yolov8n, target, barn, tmp_path, capsys):
    path, source = coco_yolov8n
    fits = matching_keys(target, source)
    left = set(target) - set(fits)  # the class branch: its hidden width is max(64, min(nc, 100)), 80 then 64
    branch = {k for k in target if k.startswith("layers.22.cv3.") and not k.endswith("num_batches_tracked")}
    assert left == branch and len(left) == 36  # a BN's step counter is a scalar: it fits any width
    assert (len(fits), len(target)) == (319, 355)  # the README's numbers (and the reference's count)

    run, out = train_from([f"model={path}"], barn, tmp_path, capsys)
    assert (f"weights {path} (yolov8n): transferred {len(fits)} of {len(target)} tensors, 0 layers from scratch, "
            f"1 in part (row 22); class outputs new: 2 classes, the file has 80") in out
    assert_trained_for_the_data(run, path, len(fits), len(target))


def test_gnv2_pt_of_80_classes_fine_tunes_onto_2(target, barn, tmp_path, capsys):
    torch.manual_seed(8)
    path = save_weights(build_model("yolov8n"), tmp_path / "coco80.pt", half=False)
    fits = matching_keys(target, read_checkpoint(path)["model"])

    run, out = train_from(["--model", str(path)], barn, tmp_path, capsys)
    assert (f"weights {path} (yolov8n): transferred {len(fits)} of {len(target)} tensors, 0 layers from scratch, "
            f"1 in part (row 22); class outputs new: 2 classes, the file has 80") in out
    assert len(fits) == 319
    assert_trained_for_the_data(run, path, len(fits), len(target))


def test_the_rebuilt_model_holds_the_files_tensors_and_the_datas_names(coco_yolov8n, target):
    path, source = coco_yolov8n
    model, weights = start_model(path, list(NAMES))
    assert (model.nc, model.names, weights, model.model_name) == (2, list(NAMES), str(path), "yolov8n")
    fits = matching_keys(target, source)
    report = transfer_weights(model, path)
    state = model.state_dict()
    assert report["transferred"] == len(fits) and all(torch.equal(state[k], source[k]) for k in fits)


def test_a_pt_of_the_datas_class_count_is_trained_as_it_is(tmp_path):
    torch.manual_seed(9)
    source = build_model("yolov8n", names=["a", "b"])
    path = save_weights(source, tmp_path / "two.pt", half=False)
    model, weights = start_model(path, list(NAMES), weights=None)
    assert weights is None and model.names == list(NAMES)
    want = source.state_dict()
    assert all(torch.equal(v, want[k]) for k, v in model.state_dict().items())


def test_model_of_other_classes_with_weights_too_is_one_line_before_any_run_folder(coco_yolov8n, barn, tmp_path,
                                                                                   capsys):
    path, _ = coco_yolov8n
    code = main(["train", f"model={path}", f"weights={path}", f"data={barn}", f"out={tmp_path / 'runs'}", *TINY_ARGS])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "80 classes but the data has 2" in err and "--weights" in err
    assert not (tmp_path / "runs").exists()


def test_val_still_refuses_a_checkpoint_of_other_classes(coco_yolov8n, barn, capsys):
    path, _ = coco_yolov8n
    assert main(["val", f"model={path}", f"data={barn}", "imgsz=64", "workers=0"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "differ from the weights' classes" in err
