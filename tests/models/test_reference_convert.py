"""Reference-format checkpoints: converted to the gnv2 model with the same outputs, and read without running
anything they name (a crafted file's code is refused, not run)."""

import builtins
import copy
import os
import pickle
import re
from collections import OrderedDict

import pytest
import torch
from reference_layout import pickle_globals, write_reference_checkpoint

from gnv2.cli import main
from gnv2.models import build_model
from gnv2.models.io import load_weights, read_checkpoint
from gnv2.models.ckpt_archive import Refusal, Storage, rebuild_tensor
from gnv2.models.reference_ckpt import RestrictedUnpickler
from gnv2.utils.errors import CheckpointError

NAMES = ["person", "cow", "calf"]


@pytest.fixture(scope="module")
def source():
    """A yolov8n with seeded weights and BN statistics that are not the defaults, so every tensor matters."""
    torch.manual_seed(0)
    model = build_model("yolov8n", names=NAMES)
    with torch.no_grad():
        for m in model.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.running_mean.uniform_(-0.2, 0.2)
                m.running_var.uniform_(0.5, 1.5)
                m.weight.uniform_(0.5, 1.5)
    return model.eval()


@pytest.fixture(scope="module")
def reference_file(tmp_path_factory, source):
    path = write_reference_checkpoint(source, tmp_path_factory.mktemp("ref") / "yolov8n.pt")
    return path, {k: v.half() if v.is_floating_point() else v for k, v in source.state_dict().items()}  # as stored


class Payload:
    """What a crafted file carries: an object whose unpickling calls ``call(*args)``."""

    def __init__(self, call, *args):
        self.call, self.args = call, args

    def __reduce__(self):
        return self.call, self.args


def test_the_file_is_in_the_reference_layout(reference_file):
    """The test file is what a real one is: the reference's globals, torch refuses it as weights-only."""
    path, _ = reference_file
    names = pickle_globals(path)
    assert {"ultralytics.nn.tasks DetectionModel", "ultralytics.nn.modules.conv Conv",
            "ultralytics.nn.modules.block C2f", "ultralytics.nn.modules.head Detect",
            "torch.nn.modules.container Sequential", "torch._utils _rebuild_tensor_v2"} <= names
    assert not any(n.startswith("gnv2") for n in names)
    with pytest.raises(pickle.UnpicklingError):
        torch.load(path, weights_only=True)


def test_convert_gives_the_source_tensors_model(reference_file, tmp_path, capsys):
    path, source = reference_file
    out = tmp_path / "gnv2-yolov8n.pt"
    assert main(["convert", str(path), "--out", str(out)]) == 0
    assert "yolov8n, 3 classes (person, cow, calf), 355 tensors" in capsys.readouterr().out

    direct = build_model("yolov8n", names=NAMES)
    direct.load_state_dict(source)
    converted, ckpt = load_weights(out)
    assert ckpt["model_name"] == "yolov8n" and converted.names == NAMES
    assert all(v.dtype == torch.float16 for v in ckpt["model"].values() if v.is_floating_point())  # as the source
    read_direct, _ = load_weights(path)  # any weights reader takes the reference file itself too
    x = torch.rand(2, 3, 96, 128, generator=torch.Generator().manual_seed(1))
    with torch.no_grad():
        expected = direct.eval()(x)
        assert torch.equal(converted(x), expected)
        assert torch.equal(read_direct(x), expected)
    assert ckpt["model"].keys() == source.keys()
    assert all(torch.equal(ckpt["model"][k], v) for k, v in source.items())


@pytest.mark.parametrize("payload", ["os.system", "builtins.exec"])
def test_a_code_running_global_is_refused_and_nothing_runs(source, tmp_path, payload, capsys):
    marker = tmp_path / "ran"
    call = (Payload(os.system, f"touch {marker}") if payload == "os.system"
            else Payload(builtins.exec, f"open({str(marker)!r}, 'w').close()"))
    path = write_reference_checkpoint(source, tmp_path / "crafted.pt", extra={"train_args": call})
    module, name = call.call.__module__, call.call.__name__  # posix.system on Linux
    assert f"{'__builtin__' if module == 'builtins' else module} {name}" in pickle_globals(path)
    with pytest.raises(CheckpointError, match=rf"refused: it names {re.escape(f'{module}.{name}')}, which"):
        read_checkpoint(path)
    assert main(["convert", str(path), "--out", str(tmp_path / "out.pt")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err and "weights_only" not in err
    assert not marker.exists() and not (tmp_path / "out.pt").exists()


def test_a_reference_file_that_fits_no_zoo_model_is_one_line(source, tmp_path):
    model = copy.deepcopy(source)
    model.layers[22].dfl.conv = torch.nn.Conv2d(17, 1, 1, bias=False)  # one tensor of another shape
    path = write_reference_checkpoint(model, tmp_path / "odd.pt")
    with pytest.raises(CheckpointError, match="match no gnv2 zoo model .*closest: yolov8n, 354 of 355 tensors fit"):
        read_checkpoint(path)


def test_a_tensor_reaching_past_its_storage_is_refused():
    storage = Storage(torch.arange(4.0))
    assert torch.equal(rebuild_tensor(storage, 1, (3,), (1,)), torch.tensor([1.0, 2.0, 3.0]))
    with pytest.raises(Refusal, match="reaching past its storage"):
        rebuild_tensor(storage, 1, (4,), (1,))
    with pytest.raises(Refusal):
        rebuild_tensor(torch.zeros(4), 0, (4,), (1,))


@pytest.mark.parametrize("case", ["missing", "out_is_a_folder"])
def test_convert_bad_arguments_are_one_line(reference_file, tmp_path, capsys, case):
    src = tmp_path / "nothere.pt" if case == "missing" else reference_file[0]
    out = tmp_path if case == "out_is_a_folder" else tmp_path / "w.pt"
    assert main(["convert", str(src), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("gnv2 convert: error: ") and err.count("\n") == 1
    assert ("weights file not found" if case == "missing" else "is a folder") in err
    assert not (tmp_path / "w.pt").exists()


class Reduces:
    """An object pickled as ``reduce`` says (callable, args, state, list items, dict items)."""

    def __init__(self, *reduce):
        self.reduce = reduce

    def __reduce__(self):
        return self.reduce


@pytest.mark.parametrize("obj, refused", [
    (Reduces(set, ([1, 2],), {"attr": 1}), "sets the state of a set"),  # BUILD only on the model's classes
    (Reduces(set, ([],), None, None, iter([("k", 1), ("j", 2)])), "SETITEMS acts on a set"),
    (Reduces(OrderedDict, (), None, iter([1, 2])), "APPENDS acts on a OrderedDict"),
])
def test_opcodes_that_mutate_touch_only_what_they_may(obj, refused):
    with pytest.raises(Refusal, match=refused):
        RestrictedUnpickler(pickle.dumps(obj, protocol=2), archive=None).load()
