"""`gnv2 train --teacher T.pt`: head distillation is zero for a student identical to its teacher, classes map
by name (a COCO teacher teaches a person/cow student; no shared class is one line), the teacher's tensors
appear nowhere in the student's checkpoint, and a tiny distilled run trains."""

import copy

import pytest
import torch
from tiny_recipe import TINY

from gnv2.cli import main
from gnv2.datasets.synth import NAMES, generate
from gnv2.models import build_model
from gnv2.models.io import read_checkpoint, save_weights
from gnv2.train.distill import class_map, feature_loss, head_distill_losses, head_inputs, identity_adapter
from gnv2.train.val_loss import PredictWithMaps
from gnv2.utils.errors import ConfigError

COCO_NAMES = ["person", "bicycle", "car", "motorcycle", "airplane", "bus", "train", "truck", "boat", "cat", "dog",
              "horse", "sheep", "cow"]


@pytest.fixture(scope="module")
def barn(tmp_path_factory):
    """8 synthetic barn images at 64 px, 2 classes (person, cow)."""
    return generate(tmp_path_factory.mktemp("barn") / "data", n=8, imgsz=64, seed=3, workers=1)


def raw_maps(model, x):
    return PredictWithMaps(model.eval())(x)[1]


@pytest.mark.parametrize("name", ["yolov8n", "yolov10n"])
def test_head_losses_are_zero_for_an_identical_student(name):
    torch.manual_seed(0)
    teacher = build_model(name, names=list(NAMES))
    student = copy.deepcopy(teacher)
    x = torch.rand(2, 3, 64, 64)
    t_raw, s_raw = raw_maps(teacher, x), raw_maps(student, x)
    if isinstance(t_raw, dict):
        t_raw, s_raw = t_raw["one2many"], s_raw["one2many"]
    pairs = class_map(student.names, teacher.names)
    cls, dfl = head_distill_losses(s_raw, t_raw, pairs, temperature=2.0)
    assert abs(float(cls.detach())) < 1e-6 and abs(float(dfl.detach())) < 1e-6
    with torch.no_grad():  # and not zero once the student differs
        student.head.cv3[0][-1].bias += 1.0
        student.head.cv2[0][-1].bias += torch.randn(64)  # a fresh head's logits are ~its biases
    cls, dfl = head_distill_losses(raw_maps(student, x) if name == "yolov8n" else raw_maps(student, x)["one2many"],
                                   t_raw, pairs, temperature=2.0)
    assert float(cls.detach()) > 1e-3 and float(dfl.detach()) > 1e-3


def test_feature_imitation_starts_at_zero_when_widths_match():
    torch.manual_seed(0)
    teacher = build_model("yolov8n", names=list(NAMES)).eval()
    student = copy.deepcopy(teacher)
    t_feats, t_hook = head_inputs(teacher)
    s_feats, s_hook = head_inputs(student)
    x = torch.rand(1, 3, 64, 64)
    with torch.no_grad():
        teacher(x), student(x)
    adapters = [identity_adapter(s.shape[1], t.shape[1]) for s, t in zip(s_feats, t_feats)]
    assert float(feature_loss(adapters, s_feats, t_feats)) == 0.0
    wider = build_model("yolov8s", names=list(NAMES)).eval()  # other widths: partial identity, above zero
    w_feats, w_hook = head_inputs(wider)
    with torch.no_grad():
        wider(x)
    adapters = [identity_adapter(s.shape[1], t.shape[1]) for s, t in zip(s_feats, w_feats)]
    assert [a.weight.shape[:2] for a in adapters] == [(t.shape[1], s.shape[1]) for s, t in zip(s_feats, w_feats)]
    assert float(feature_loss(adapters, s_feats, w_feats)) > 0.0
    for hook in (t_hook, s_hook, w_hook):
        hook.remove()


def test_classes_map_by_name_and_no_shared_class_is_refused():
    assert class_map(["person", "cow"], COCO_NAMES) == [(0, 0), (1, 13)]
    assert class_map(["Cow ", "tractor"], COCO_NAMES) == [(0, 13)]  # a student class the teacher lacks: untaught
    with pytest.raises(ConfigError, match="no class in common.*tractor"):
        class_map(["tractor", "silo"], COCO_NAMES, "coco.pt")


def test_a_coco_teacher_teaches_only_the_shared_classes():
    """The student's class 1 (cow) is compared with the teacher's class 13 (cow), nothing else."""
    torch.manual_seed(1)
    teacher = build_model("yolov8n", names=COCO_NAMES)
    student = build_model("yolov8n", names=list(NAMES))
    x = torch.rand(1, 3, 64, 64)
    t_raw, s_raw = raw_maps(teacher, x), raw_maps(student, x)
    nc_t, reg = len(COCO_NAMES), 64
    for t in t_raw:  # a fresh head scores every class alike: make the teacher's cow stand out
        t[:, reg + 13] += 3.0
    # make the student's class logits equal to the teacher's mapped ones, its box logits too: zero loss
    same = [torch.cat((t[:, :reg], t[:, reg:][:, [0, 13]]), 1) for t in t_raw]
    cls, dfl = head_distill_losses(same, t_raw, class_map(NAMES, COCO_NAMES))
    assert abs(float(cls.detach())) < 1e-6 and abs(float(dfl.detach())) < 1e-6
    wrong = [torch.cat((t[:, :reg], t[:, reg:][:, [0, 12]]), 1) for t in t_raw]  # sheep where cow belongs
    assert float(head_distill_losses(wrong, t_raw, class_map(NAMES, COCO_NAMES))[0].detach()) > 1e-3
    assert t_raw[0].shape[1] == reg + nc_t and s_raw[0].shape[1] == reg + 2


def tiny_run(data, out, *extra):
    args = [f"{k}={v}" for k, v in TINY.items()]
    return main(["train", "--model", "yolov8n", f"data={data}", f"out={out}", "name=st", *args, *extra])


@pytest.mark.slow
def test_a_tiny_distilled_run_trains_and_keeps_the_teacher_out(barn, tmp_path, capsys):
    torch.manual_seed(5)
    teacher = build_model("yolov8n", names=COCO_NAMES)
    teacher_pt = save_weights(teacher, tmp_path / "coco_teacher.pt")
    code = tiny_run(barn, tmp_path / "runs", f"teacher={teacher_pt}", "distill_feat=0.5")
    out = capsys.readouterr()
    assert code == 0, out.err
    run = tmp_path / "runs" / "st"
    assert "teacher " in out.out and "s this epoch" in out.out
    rows = (run / "distill.csv").read_text().splitlines()
    assert rows[0] == "epoch,teacher_s,distill_cls,distill_dfl,distill_feat" and len(rows) == 2
    epoch, seconds, cls, dfl, feat = rows[1].split(",")
    assert epoch == "1" and float(seconds) > 0 and float(cls) > 0 and float(dfl) > 0 and float(feat) > 0
    teacher_tensors = [v.float() for v in read_checkpoint(teacher_pt)["model"].values()
                       if v.is_floating_point() and v.numel() > 16]
    for name in ("last.pt", "best.pt"):
        ck = read_checkpoint(run / "weights" / name)
        held = [v.float() for v in ck["model"].values() if torch.is_tensor(v) and v.is_floating_point()]
        assert not any(k.startswith(("teacher", "adapter")) for k in ck["model"])
        assert ck["model_cfg"] and '"nc": 2' in ck["model_cfg"]
        same = [t for t in teacher_tensors for h in held if h.shape == t.shape and torch.equal(h, t)]
        assert same == [], f"{name} holds {len(same)} of the teacher's tensors"


def test_a_teacher_without_shared_classes_is_one_line(barn, tmp_path, capsys):
    teacher_pt = save_weights(build_model("yolov8n", names=["tractor", "silo"]), tmp_path / "farm.pt")
    code = tiny_run(barn, tmp_path / "runs", f"teacher={teacher_pt}")
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "no class in common" in err[0] and "farm.pt" in err[0]
    assert not (tmp_path / "runs" / "st").exists()  # refused before any run folder


@pytest.mark.slow
def test_distillation_under_torchrun_two_cpu_ranks(barn, tmp_path):
    """Each rank runs its own teacher; the adapters' gradients are averaged (gloo); rank 0 writes distill.csv."""
    import os
    import subprocess
    import sys

    teacher_pt = save_weights(build_model("yolov8n", names=COCO_NAMES), tmp_path / "t.pt")
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2", "-m", "gnv2",
           "train", "--data", str(barn), "--model", "yolov8n", "--teacher", str(teacher_pt), "--distill-feat", "0.5",
           "--device", "cpu", "--out", str(tmp_path), "--name", "ddp", "--batch", "4",
           *[f"{k}={v}" for k, v in TINY.items() if k != "batch"]]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=dict(os.environ, OMP_NUM_THREADS="1"))
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    rows = (tmp_path / "ddp" / "distill.csv").read_text().splitlines()
    assert len(rows) == 2 and float(rows[1].split(",")[1]) > 0


def test_feature_adapters_and_their_optimizer_continue_on_resume(tmp_path):
    """A killed run's last.pt carries the adapters and their Adam (the trainer saves ``Distiller.state()``);
    a fresh Distiller that loads it holds the same tensors and steps; best.pt / a stripped file carries none."""
    from gnv2.train.checkpoint import build_checkpoint, save_checkpoint, strip_checkpoint
    from gnv2.train.distill import Distiller
    from gnv2.utils.defaults import load_defaults

    torch.manual_seed(0)
    hyp = dict(load_defaults(), distill_feat=0.5)
    teacher = build_model("yolov8s", names=list(NAMES)).eval()
    student = build_model("yolov8n", names=list(NAMES))
    first = Distiller(teacher, student, student.names, hyp)
    x = torch.rand(2, 3, 64, 64)
    student.train()
    first(x, student(x)).backward()
    first.step()
    state = first.state()
    moved = [a.weight.detach().clone() for a in first.adapters]
    second = Distiller(teacher, student, student.names, hyp)
    assert not all(torch.equal(a.weight, m) for a, m in zip(second.adapters, moved))  # identity start: differs
    second.load(state)
    assert all(torch.equal(a.weight, m) for a, m in zip(second.adapters, moved))
    assert second.adapter_opt.state_dict()["state"][0]["step"] == first.adapter_opt.state_dict()["state"][0]["step"] == 1
    path = save_checkpoint(dict(build_checkpoint(student, model=student, config={}), distill=state), tmp_path / "last.pt")
    assert "distill" in read_checkpoint(path) and "distill" not in read_checkpoint(strip_checkpoint(path))
    assert Distiller(teacher, student, student.names, dict(hyp, distill_feat=0.0)).state() is None
