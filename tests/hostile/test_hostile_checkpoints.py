"""Hostile checkpoints, a table per kind: what a file can make us allocate, structures trusted after
unpickling, resume state trusted. Each file is a valid yolov8n changed in one way; every command that
reads it must refuse it in one ``gnv2 CMD: error:`` line naming the file and the field, exit 2, no
traceback, no run folder or output left, the inputs byte-identical. The amplification rows are also
run in a child process whose peak RSS is read: a refusal never costs more than the imports + 64 MiB.
"""

import json
import subprocess
import sys

import pytest
import torch
from hostile import ckpt_cases as c
from hostile.harness import Result, assert_one_error, assert_unchanged, run_gnv2, snapshot

from gnv2.cli import main
from gnv2.datasets.synth import generate

MIB = 1 << 20
PEAK_SLACK = 64 * MIB  # what a refused hostile file may add to the peak RSS of the imports and the file


def _set(mapping, key, value):
    mapping[key] = value


def _module(ref, *path):
    """A module of a reference-layout tree by its names (``"model", "0"``)."""
    for name in path:
        ref = ref._modules[name]
    return ref


def _deep(depth=5000):
    nested = []
    for _ in range(depth):
        nested = [nested]
    return nested


def _bomb(src, dst, numel=c.HUGE):
    """The largest (float16) storage declared as ``numel`` elements, its member that many deflated zeros."""
    name, key = c.largest_storage(src)
    pkl = c.patch_numel(c.pickle_bytes(src), key, numel)
    return c.rezip(src, dst, replace={c.pickle_name(src): pkl}, streams={name: (bytes(MIB), numel * 2 // MIB)})


def _claimed(src, dst):
    """The largest storage declared as 2^28 half elements, and the zip's directory claiming 512 MiB for it."""
    name, key = c.largest_storage(src)
    c.rezip(src, dst, replace={c.pickle_name(src): c.patch_numel(c.pickle_bytes(src), key, c.HUGE)})
    return c.claim_size(dst, name, 2 * c.HUGE)


def _resized(src, dst, delta):
    name, _ = c.largest_storage(src)
    data = dict(c.members(src))[name]
    return c.rezip(src, dst, replace={name: data[:delta] if delta < 0 else data + bytes(delta)})


W = "layers.0.conv.weight"  # (16, 3, 3, 3) in yolov8n
GNV2 = {  # gnv2 .pt: name -> (change of the weights dict, words of the refusal)
    "stride0-huge": (lambda ck: _set(ck["model"], W, torch.zeros(1).expand(c.HUGE)), ["overlaps itself", "268435456"]),
    "stride0-model-shape": (lambda ck: _set(ck["model"], W, torch.zeros(1, 1, 1, 1).expand(16, 3, 3, 3)),
                            ["stride (0, 0, 0, 0)", "overlaps itself"]),
    "overlapping": (lambda ck: _set(ck["model"], W, c.View(c.storage_of(432), 0, (16, 3, 3, 3), (1, 1, 1, 1))),
                    ["overlaps itself"]),
    "out-of-range": (lambda ck: _set(ck["model"], W, c.View(c.storage_of(4), 0, (16, 3, 3, 3), (27, 9, 3, 1))),
                     ["reaching past its storage (4 elements)"]),
    "negative-stride": (lambda ck: _set(ck["model"], W, c.View(c.storage_of(432), 431, (16, 3, 3, 3), (-27, 9, 3, 1))),
                        ["stride (-27, 9, 3, 1)"]),
    "huge-offset": (lambda ck: _set(ck["model"], W, c.View(c.storage_of(432), 2**70, (16, 3, 3, 3), (27, 9, 3, 1))),
                    ["reaching past its storage"]),
    "shape-mismatch": (lambda ck: _set(ck["model"], W, torch.zeros(64, 3, 3, 3)),
                       ["tensor layers.0.conv.weight has shape (64, 3, 3, 3)", "(16, 3, 3, 3)"]),
    "tensor-missing": (lambda ck: ck["model"].pop(W), ["1 tensors missing (layers.0.conv.weight)"]),
    "names-deep": (lambda ck: _set(ck, "names", _deep()), ["'names' is a list of 1, expected 2 class names"]),
    "names-gaps": (lambda ck: _set(ck, "names", {0: "cow", 5: "calf"}), ["'names' has 2 keys that are not 0..1"]),
    "names-mixed": (lambda ck: _set(ck, "names", {0: "cow", "1": "calf"}), ["keys of types ['int', 'str']"]),
    "cfg-a-list": (lambda ck: _set(ck, "model_cfg", "[1, 2]"), ["lacks a model config"]),
    "cfg-rows": (lambda ck: _set(ck, "model_cfg", json.dumps(dict(json.loads(ck["model_cfg"]), backbone="x"))),
                 ["model_cfg backbone is a str"]),
    "cfg-nc-huge": (lambda ck: _set(ck, "model_cfg", json.dumps(dict(json.loads(ck["model_cfg"]), nc=10**30))),
                    ["nc from 1 to 10000"]),
    "cfg-deep": (lambda ck: _set(ck, "model_cfg", "[" * 100_000 + "]" * 100_000), ["nests deeper"]),
    "conf-a-str": (lambda ck: _set(ck, "conf", "high"), ["'conf' is a str, expected a confidence"]),
    "config-a-list": (lambda ck: _set(ck, "config", [640]), ["'config' is a list of 1, expected a dict"]),
    "imgsz-a-str": (lambda ck: _set(ck, "config", {"imgsz": "640"}), ["config imgsz is a str"]),
}
REFERENCE = {  # reference layout: name -> (change of the module tree, extra entries, words of the refusal)
    "stride0-huge": (lambda ref: _module(ref, "model", "22").register_buffer(
        "huge", torch.zeros(1, dtype=torch.half).expand(c.HUGE)), None, ["overlaps itself", "268435456"]),
    "out-of-range": (lambda ref: _set(_module(ref, "model", "0", "conv")._parameters, "weight",
                                      c.View(c.storage_of(4), 0, (16, 3, 3, 3), (27, 9, 3, 1))), None,
                     ["reaching past its storage"]),
    "module-table-a-list": (lambda ref: _set(ref.__dict__, "_modules", list(ref._modules.values())), None,
                            ["the model _modules is a list of 1, not a dict"]),
    "rows-a-list": (lambda ref: _set(_module(ref, "model").__dict__, "_modules", list(ref.model._modules.values())),
                    None, ["model _modules is a list of 23, not a dict"]),
    "names-mixed": (lambda ref: _set(ref.__dict__, "names", {0: "cow", "1": "calf"}), None,
                    ["names has keys of types ['int', 'str']"]),
    "names-gaps": (lambda ref: _set(ref.__dict__, "names", {0: "cow", 2: "calf"}), None, ["keys that are not 0..1"]),
    "names-deep": (lambda ref: _set(ref.__dict__, "names", _deep()), None, ["names is a list of 1"]),
    "non-persistent-an-int": (lambda ref: _set(_module(ref, "model", "0").__dict__, "_non_persistent_buffers_set", 5),
                              None, ["model.0 _non_persistent_buffers_set is an int"]),
    "parameters-a-list": (lambda ref: _set(_module(ref, "model", "1").__dict__, "_parameters", [1]), None,
                          ["model.1 _parameters is a list of 1, not a dict"]),
    "train-args-a-list": (None, {"train_args": [1, 2]}, ["train_args is a list of 2, not a dict"]),
    "yaml-a-list": (lambda ref: _set(ref.__dict__, "yaml", [1]), None, ["yaml is a list of 1, not a dict"]),
    "nc-a-str": (lambda ref: _set(ref.__dict__, "yaml", dict(ref.yaml, nc="two")), None, ["no class count", "a str"]),
}
ARCHIVE = {  # the zip itself: name -> (how it is made from the valid file of its format, words)
    "ref-bomb": (lambda src, dst: _bomb(src["ref"], dst), ["is compressed", "inflate to 536870912"]),
    "gnv2-bomb": (lambda src, dst: _bomb(src["gnv2"], dst), ["is compressed", "inflate to 536870912"]),
    "ref-claimed-size": (lambda src, dst: _claimed(src["ref"], dst), ["zip members claim", "more than the file's"]),
    "gnv2-storage-short": (lambda src, dst: _resized(src["gnv2"], dst, -100), ["bytes but its pickle declares"]),
    "ref-storage-long": (lambda src, dst: _resized(src["ref"], dst, 8), ["bytes but its pickle declares"]),
    "gnv2-deflated-small": (lambda src, dst: c.rezip(src["gnv2"], dst, deflate=[c.pickle_name(src["gnv2"])]),
                            ["data.pkl' is compressed"]),
}
RESUME = {  # last.pt: name -> (change of the checkpoint dict, words)
    "rng-an-int": (lambda ck: _set(ck, "rng", 3), ["rng is an int"]),
    "rng-torch-shape": (lambda ck: _set(ck["rng"], "torch", torch.zeros(3, dtype=torch.uint8)), ["rng.torch is"]),
    "rng-python-version": (lambda ck: _set(ck["rng"], "python", (99, *ck["rng"]["python"][1:])),
                           ["rng.python is not a Mersenne Twister state"]),
    "optimizer-a-list": (lambda ck: _set(ck, "optimizer", [1]), ["optimizer is a list of 1"]),
    "optimizer-group-short": (lambda ck: ck["optimizer"]["param_groups"][1]["params"].pop(),
                              ["optimizer.param_groups[1].params is a list of"]),
    "optimizer-buffer-shape": (lambda ck: _set(ck["optimizer"]["state"], 0, {"momentum_buffer": torch.zeros(2)}),
                               ["optimizer.state[0].'momentum_buffer'"]),
    "epoch-a-str": (lambda ck: _set(ck, "epoch", "1"), ["'epoch' is a str"]),
    "epoch-negative": (lambda ck: _set(ck, "epoch", -1), ["epoch is an int -1"]),
    "epoch-past-epochs": (lambda ck: _set(ck, "epoch", 99), ["epoch is an int 99", "the run's 3"]),
    "partial-a-list": (lambda ck: _set(ck, "partial", [1]), ["partial is a list of 1"]),
    "partial-count-a-str": (lambda ck: _set(ck["partial"], "count", "2"), ["partial.count is a str"]),
    "train-model-a-list": (lambda ck: _set(ck, "train_model", [1]), ["'train_model' is a list of 1"]),
    "train-model-shape": (lambda ck: _set(ck["train_model"], W, torch.zeros(8, 3, 3, 3)),
                          ["'train_model' tensor layers.0.conv.weight has shape (8, 3, 3, 3)"]),
    "scheduler-epoch-a-str": (lambda ck: _set(ck["scheduler"], "last_epoch", "1"), ["scheduler.last_epoch is a str"]),
    "iteration-negative": (lambda ck: _set(ck, "iteration", -5), ["iteration is an int"]),
}


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """Every hostile file of the tables (plus the valid ones they were made from) and a tiny dataset."""
    root = tmp_path_factory.mktemp("hostile_ckpt")
    model = c.tiny_model()
    made = {"gnv2": c.write_gnv2(model, root / "gnv2.pt"), "ref": c.write_reference(model, root / "ref.pt"),
            "last": c.write_changed(c.resume_dict(model), root / "last.pt", lambda ck: None)}
    weights, resume = torch.load(made["gnv2"], weights_only=True), c.resume_dict(model)
    for name, (change, _) in GNV2.items():
        made[f"gnv2-{name}"] = c.write_changed(weights, root / f"gnv2-{name}.pt", change)
    for name, (change, extra, _) in REFERENCE.items():
        made[f"ref-{name}"] = c.write_reference(model, root / f"ref-{name}.pt", change, extra)
    for name, (make, _) in ARCHIVE.items():
        made[name] = make(made, root / f"{name}.pt")
    for name, (change, _) in RESUME.items():
        (root / f"resume-{name}" / "weights").mkdir(parents=True)  # last.pt lives in its run folder
        made[f"resume-{name}"] = c.write_changed(resume, root / f"resume-{name}" / "weights" / "last.pt", change)
    made["data"] = generate(root / "data", n=4, imgsz=64, seed=0)
    return made


WEIGHTS_CASES = ([(f"gnv2-{k}", w) for k, (_, w) in GNV2.items()]
                 + [(f"ref-{k}", w) for k, (*_, w) in REFERENCE.items()] + [(k, w) for k, (_, w) in ARCHIVE.items()])
COMMANDS = {  # command -> its argv reading weights file F (T: a scratch folder that must stay empty)
    "convert": lambda f, d, t: ["convert", f, "--out", t / "out.pt"],
    "val": lambda f, d, t: ["val", "--weights", f, "--data", d, "--workers", "0", "--out", t / "val"],
    "train --weights": lambda f, d, t: ["train", "--data", d, "--weights", f, "--epochs", "1", "--imgsz", "64",
                                        "--workers", "0", "--out", t / "runs"],
    "train --model": lambda f, d, t: ["train", "--data", d, "--model", f, "--epochs", "1", "--imgsz", "64",
                                      "--workers", "0", "--out", t / "runs"],
    "export": lambda f, d, t: ["export", "--weights", f, "--out", t / "x.onnx"],
}


def _in_process(argv, capsys):
    capsys.readouterr()
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return Result(rc, out, err)


def test_the_valid_files_load(files):
    from gnv2.models.io import load_weights
    from gnv2.train.resume_check import check_resume_state

    for name in ("gnv2", "ref"):
        model, _ = load_weights(files[name])
        assert model.names == c.NAMES
    model, ckpt = load_weights(files["last"])
    check_resume_state(ckpt, files["last"], model)


# every file through convert and one other reader, in turn, so that each command meets a third of the files
READERS = [(case, words, ("convert", command)) for (case, words), command in
           zip(WEIGHTS_CASES, [k for k in COMMANDS if k != "convert"] * len(WEIGHTS_CASES))]


@pytest.mark.parametrize("case, words, commands", READERS, ids=[f"{k}-{cmd[1]}" for k, _, cmd in READERS])
def test_a_hostile_weights_file_is_one_line(files, case, words, commands, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    path, scratch = files[case], tmp_path / "scratch"
    scratch.mkdir()
    before = snapshot(path, files["data"].parent)
    for command in commands:
        argv = COMMANDS[command](path, files["data"], scratch)
        assert_one_error(_in_process(argv, capsys), command.split()[0], str(path), *words)
    assert_unchanged(before, path, files["data"].parent)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scratch"] and not any(scratch.iterdir())


@pytest.mark.parametrize("case", RESUME)
def test_a_hostile_resume_state_is_one_line(files, case, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    path = files[f"resume-{case}"]
    run = path.parent.parent
    before = snapshot(run)
    assert_one_error(_in_process(["train", "--resume", path], capsys), "train", str(path), *RESUME[case][1])
    assert_unchanged(before, run)  # the run folder is not touched (args.yaml, results.csv, last.pt)
    assert not any(tmp_path.iterdir())


# the same refusals from the real command line, in child processes (one per command that reads a .pt)
CHILD_CASES = [("convert", "ref-bomb"), ("train --weights", "ref-module-table-a-list")]


@pytest.mark.parametrize("command, case", CHILD_CASES)
def test_the_command_line_refuses_in_one_line(files, command, case, tmp_path):
    path, scratch = files[case], tmp_path / "scratch"
    scratch.mkdir()
    before = snapshot(path)
    result = run_gnv2(*COMMANDS[command](path, files["data"], scratch), cwd=tmp_path)
    assert_one_error(result, command.split()[0], str(path), *dict(WEIGHTS_CASES)[case])
    assert_unchanged(before, path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scratch"] and not any(scratch.iterdir())


def test_train_resume_refuses_from_the_command_line(files, tmp_path):
    path = files["resume-epoch-a-str"]
    before = snapshot(path.parent.parent)
    result = run_gnv2("train", "--resume", path, cwd=tmp_path)
    assert_one_error(result, "train", str(path), "'epoch' is a str")
    assert_unchanged(before, path.parent.parent)


PEAK_CHILD = """
import json, resource, sys
from gnv2.cli import main
peak = lambda: resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
runs = json.loads(sys.argv[1])
main(runs[0])  # warm-up: the first command's imports
base, peaks = peak(), []
for argv in runs[1:]:
    peaks.append([main(argv), peak()])
print(json.dumps({"base": base, "peaks": peaks}))
"""
AMPLIFYING = ["ref-bomb", "gnv2-bomb", "ref-claimed-size", "ref-stride0-huge", "gnv2-stride0-huge", "gnv2-huge-offset",
              "gnv2-storage-short"]


def test_a_refusal_costs_no_memory(files, tmp_path):
    """Peak RSS of one child running every amplifying file through convert and val: none raises the peak
    above the imports' by more than the file and PEAK_SLACK. The valid file's conversion runs last, as the
    control that the peak is measured at all (it builds a model and writes its weights)."""
    runs = [["convert", str(files["gnv2-cfg-a-list"]), "--out", str(tmp_path / "w.pt")]]
    for case in AMPLIFYING:
        runs.append(["convert", str(files[case]), "--out", str(tmp_path / "out.pt")])
        runs.append(["val", "--weights", str(files[case]), "--data", str(files["data"]), "--workers", "0"])
    runs.append(["convert", str(files["ref"]), "--out", str(tmp_path / "good.pt")])
    proc = subprocess.run([sys.executable, "-c", PEAK_CHILD, json.dumps(runs)], capture_output=True, text=True,
                          cwd=tmp_path, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    report = json.loads(proc.stdout.splitlines()[-1])
    *refused, (good_rc, good_peak) = report["peaks"]
    assert [rc for rc, _ in refused] == [2] * len(refused), proc.stderr
    assert good_rc == 0 and (tmp_path / "good.pt").is_file()
    biggest = max(files[case].stat().st_size for case in AMPLIFYING)
    assert max(p for _, p in refused) - report["base"] <= biggest + PEAK_SLACK, report
    assert proc.stderr.count("error:") == len(refused) + 1 and "Traceback" not in proc.stderr  # + the warm-up
