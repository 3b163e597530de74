"""Every bad input a user can type or hand over, for every command: exit code, exactly one stderr line
(``gnv2 CMD: error: ...``), no traceback, nothing written; and the Python API's twin of each row raises
the matching UserError subclass with the very same words (the checks live once, in gnv2.utils.checks).

The rows are issue 13's table (broken .pt, devices, sizes, batches, outputs, ONNX graphs, duplicate
class names, escaping COCO file names, ...) plus their neighbours. Tiny everything: a yolov8n built and
saved (never trained), 64 px synthetic frames, and rows that fail before any real work.
"""

import json
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional

import numpy as np
import onnx
import pytest
import torch
from onnx import TensorProto, helper

import gnv2
from export_helpers import colour_finder_onnx
from gnv2.ablate.api import ablate
from gnv2.ablate.profiles import ProfileCache
from gnv2.cli import main
from gnv2.datasets.check import check_dataset
from gnv2.datasets.config import load_data_config
from gnv2.datasets.convert import convert
from gnv2.datasets.expand import expand_dataset
from gnv2.datasets.imageio import encode_image
from gnv2.datasets.synth import generate
from gnv2.eval.validate import validate_weights
from gnv2.export.exporter import export
from gnv2.models import build_model
from gnv2.models.io import save_weights, weights_dict
from gnv2.runtime.metadata import set_onnx_metadata
from gnv2.runtime.predict import predict
from gnv2.train import train
from gnv2.utils.errors import CheckpointError, ConfigError, DataError, UnsupportedError, UserError

NAMES = ["person", "cow"]
NO_GPU = pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has a CUDA GPU")
BROKEN_PT = {  # a .pt that torch loads safely but that holds the wrong things -> the change to its dict
    "cfg_not_json": {"model_cfg": "{not json"},
    "cfg_missing": {"model_cfg": None},
    "model_a_list": {"model": [1, 2, 3]},
    "names_a_string": {"names": "person"},
}


class Pickled:
    """Any class of ours: torch.load(weights_only=True) refuses to rebuild it."""


def _onnx_with_meta(path, out_shape, imgsz):
    """A valid ONNX graph (1, 3, S, S) -> ``out_shape`` carrying gnv2 metadata: loads, but is no detector."""
    x = helper.make_tensor_value_info("images", TensorProto.FLOAT, [1, 3, imgsz, imgsz])
    y = helper.make_tensor_value_info("y", TensorProto.FLOAT, out_shape)
    model = helper.make_model(helper.make_graph([helper.make_node("Relu", ["images"], ["y"])], "g", [x], [y]),
                              opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    meta = {"model_name": "relu", "names": NAMES, "nc": 2, "stride": [8, 16, 32], "imgsz": [imgsz, imgsz],
            "batch": 1, "dynamic": False, "end2end": False, "nms": None, "format": "onnx"}
    onnx.save(set_onnx_metadata(model, meta), str(path))
    return path


def _relabel_onnx(src, path, **meta_changes):
    proto = onnx.load(str(src))
    meta = {p.key: json.loads(p.value) for p in proto.metadata_props}
    onnx.save(set_onnx_metadata(proto, dict(meta, **meta_changes)), str(path))
    return path


def _coco_escaping(root: Path):
    """A COCO folder whose file_name climbs out of it to a real image (which must never be read)."""
    src = root / "a" / "coco"
    (src / "annotations").mkdir(parents=True)
    (root / "a" / "secret.jpg").write_bytes(encode_image(np.full((8, 8, 3), 99, np.uint8)))
    ann = {"images": [{"id": 1, "file_name": "../../secret.jpg", "width": 8, "height": 8}],
           "annotations": [{"id": 1, "image_id": 1, "category_id": 1, "bbox": [1, 1, 4, 4], "iscrowd": 0}],
           "categories": [{"id": 1, "name": "person"}]}
    (src / "annotations" / "instances_train.json").write_text(json.dumps(ann))
    return src


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    root = tmp_path_factory.mktemp("bad_inputs")
    data = generate(root / "synth", n=6, imgsz=64, seed=0)
    model = build_model("yolov8n", nc=2, names=NAMES)
    e = {"root": root, "data": data, "pt": save_weights(model, root / "good.pt")}
    good = weights_dict(model)
    for kind, change in BROKEN_PT.items():
        broken = {k: v for k, v in dict(good, **change).items() if v is not None}
        torch.save(broken, root / f"{kind}.pt")
        e[kind] = root / f"{kind}.pt"
    torch.save(dict(good, model=Pickled()), root / "pickled.pt")
    e["pickled"] = root / "pickled.pt"
    text = data.read_text()
    e["dupnames"] = data.parent / "dup.yaml"
    e["dupnames"].write_text(text.replace("1: cow", "1: person"))
    allbad = root / "allbad"
    shutil.copytree(data.parent, allbad)
    for image in (allbad / "images" / "train").iterdir():
        image.write_bytes(b"")  # every train image zero bytes; val stays good
    e["allbad"] = allbad / "data.yaml"
    e["frames"] = root / "frames"
    e["frames"].mkdir()
    for i in range(2):
        (e["frames"] / f"f{i}.png").write_bytes(encode_image(np.full((64, 64, 3), 60 * i, np.uint8), ".png"))
    e["zero_jpg"] = root / "zero.jpg"
    e["zero_jpg"].write_bytes(b"")
    e["finder64"] = colour_finder_onnx(root / "finder64.onnx", imgsz=64)
    e["onnx_meta_320"] = _relabel_onnx(e["finder64"], root / "meta320.onnx", imgsz=[320, 320])
    e["onnx_not_detector"] = _onnx_with_meta(root / "relu.onnx", [1, 3, 64, 64], 64)
    e["coco_escape"] = _coco_escaping(root)
    e["grid"] = root / "grid.yaml"
    e["grid"].write_text("train: {imgsz: 64, epochs: 1}\nrows: [yolov8n]\n")
    e["afile"] = root / "afile"
    e["afile"].write_text("")
    e["adir"] = root / "adir"
    e["adir"].mkdir()
    return e


@dataclass
class Case:
    id: str
    argv: list  # "{key}" is env[key], "{out}" the row's own output path (never created beforehand)
    code: int
    fragment: str  # a piece of the one stderr line
    api: Optional[Callable] = None  # (env, out) -> call of the Python API that must raise...
    error: type = UserError  # ...this, with the CLI's words


TRAIN = ["train", "--data", "{data}", "--imgsz", "64", "--epochs", "1", "--workers", "0", "--out", "{out}"]
VAL = ["val", "--weights", "{pt}", "--data", "{data}", "--workers", "0", "--save-json", "--out", "{out}"]
PREDICT = ["predict", "--weights", "{pt}", "--source", "{frames}", "--out", "{out}"]
EXPORT = ["export", "--weights", "{pt}", "--no-parity", "--out", "{out}/m.onnx"]
ABLATE = ["ablate", "--grid", "{grid}", "--data", "{data}", "--out", "{out}"]


def _train(**kw):
    return lambda e, o: train("yolov8n", str(e["data"]), **dict(dict(imgsz=64, epochs=1, workers=0, out=str(o)), **kw))


def _val(weights="pt", **kw):
    return lambda e, o: validate_weights(e[weights], e["data"], **dict(dict(workers=0, save_json=True, out=o), **kw))


def _predict(weights="pt", source="frames", **kw):
    return lambda e, o: predict(e[weights], e[source], o, **kw)


def _export(weights="pt", **kw):
    return lambda e, o: export(str(e[weights]), parity=False, out=o / "m.onnx", **kw)


def _ablate(**kw):
    return lambda e, o: ablate(e["grid"], data=e["data"], out=o, **kw)


CASES = [
    # --- devices: train, val, ablate alike
    Case("train-device-tpu", TRAIN + ["--device", "tpu"], 2, "--device 'tpu': not a device", _train(device="tpu")),
    Case("train-device-0,1", TRAIN + ["--device", "0,1"], 2, "torchrun", _train(device="0,1")),
    Case("train-device-0", TRAIN + ["--device", "0"], 2, "e.g. cuda:0", _train(device="0")),
    Case("val-device-tpu", VAL + ["--device", "tpu"], 2, "--device 'tpu'", _val(device="tpu")),
    Case("val-device-0,1", VAL + ["--device", "0,1"], 2, "torchrun", _val(device="0,1")),
    Case("ablate-device-tpu", ABLATE + ["--device", "tpu"], 2, "--device 'tpu'", _ablate(device="tpu")),
    Case("ablate-device-0,1", ABLATE + ["--device", "0,1"], 2, "torchrun", _ablate(device="0,1")),
    # --- numbers
    Case("train-lr0", TRAIN + ["--lr0", "-1"], 2, "--lr0 -1.0: must be a number > 0", _train(lr0=-1)),
    Case("train-workers", TRAIN + ["--workers", "-1"], 2, "--workers -1: must be >= 0", _train(workers=-1)),
    Case("train-batch", TRAIN + ["--batch", "0"], 2, "batch must be >= 1", _train(batch=0), ConfigError),
    Case("train-imgsz", TRAIN + ["--imgsz", "33"], 2, "multiple of 32", _train(imgsz=33), ConfigError),
    Case("val-imgsz", VAL + ["--imgsz", "33"], 2, "--imgsz 33: must be a positive multiple of 32 (the model's "
         "largest stride); use 32 or 64", _val(imgsz=33)),
    Case("val-batch", VAL + ["--batch", "0"], 2, "--batch 0: must be >= 1", _val(batch=0)),
    Case("val-workers", VAL + ["--workers", "-1"], 2, "--workers -1", _val(workers=-1)),
    Case("val-conf", VAL + ["--conf", "2"], 2, "--conf 2.0: must be a number between 0 and 1", _val(conf=2.0)),
    Case("predict-imgsz-33", PREDICT + ["--imgsz", "33"], 2, "use 32 or 64", _predict(imgsz=33)),
    Case("predict-imgsz-0", PREDICT + ["--imgsz", "0"], 2, "--imgsz 0: must be a positive multiple of 32"),
    Case("predict-conf", PREDICT + ["--conf", "-1"], 2, "--conf -1.0", _predict(conf=-1.0)),
    Case("predict-max-det", PREDICT + ["--max-det", "0"], 2, "--max-det 0", _predict(max_det=0)),
    Case("export-imgsz-0", EXPORT + ["--imgsz", "0"], 2, "--imgsz 0: must be a positive multiple of 32",
         _export(imgsz=0)),
    Case("export-batch", EXPORT + ["--batch", "0"], 2, "--batch 0", _export(batch=0)),
    Case("data-check-workers", ["data", "check", "--data", "{data}", "--workers", "-1"], 2, "--workers -1",
         lambda e, o: check_dataset(load_data_config(e["data"]), workers=-1)),
    Case("augment-workers", ["augment", "--data", "{data}", "--out", "{out}", "--workers", "-1"], 2, "--workers -1",
         lambda e, o: expand_dataset(e["data"], o, workers=-1)),
    Case("ablate-set-lr0", ABLATE + ["--set", "lr0=-1"], 2, "--lr0 -1.0", _ablate(settings={"lr0": -1})),
    # --- output paths that cannot be written
    Case("train-out-file", TRAIN + ["--out", "{afile}"], 2, "is a file, not a folder",
         lambda e, o: train("yolov8n", str(e["data"]), imgsz=64, out=str(e["afile"]))),
    Case("val-out-file", VAL + ["--out", "{afile}"], 2, "is a file, not a folder",
         lambda e, o: _val()(e, e["afile"])),
    Case("predict-out-file", PREDICT + ["--out", "{afile}"], 2, "is a file, not a folder",
         lambda e, o: _predict()(e, e["afile"])),
    Case("predict-out-under-file", PREDICT + ["--out", "{afile}/sub"], 2, "which is a file"),
    Case("predict-source-missing", PREDICT + ["--source", "{root}/nothing"], 2, "no such file or folder"),
    Case("predict-single-zero-byte", PREDICT + ["--weights", "{finder64}", "--source", "{zero_jpg}"], 2,
         "zero.jpg: zero-byte file", _predict("finder64", source="zero_jpg"), DataError),
    Case("export-out-dir", EXPORT + ["--out", "{adir}"], 2, "is a folder; give the path of the file",
         lambda e, o: export(str(e["pt"]), parity=False, out=e["adir"])),
    Case("synth-out-file", ["data", "synth", "--out", "{afile}", "--n", "2", "--imgsz", "64"], 2, "is a file",
         lambda e, o: generate(e["afile"], n=2, imgsz=64)),
    Case("augment-out-file", ["augment", "--data", "{data}", "--out", "{afile}"], 2, "is a file",
         lambda e, o: expand_dataset(e["data"], e["afile"])),
    # --- data
    Case("train-every-image-bad", ["train", "--data", "{allbad}", "--imgsz", "64", "--epochs", "1", "--workers", "0",
                                   "--out", "{out}"], 2, "none of the 5 images is usable",
         lambda e, o: train("yolov8n", str(e["allbad"]), imgsz=64, epochs=1, workers=0, out=str(o)), DataError),
    Case("train-dup-names", ["train", "--data", "{dupnames}", "--imgsz", "64", "--out", "{out}"], 2,
         "'names' lists 'person' twice (class 0 and class 1)",
         lambda e, o: train("yolov8n", str(e["dupnames"]), imgsz=64, out=str(o)), ConfigError),
    Case("val-dup-names", VAL + ["--data", "{dupnames}"], 2, "twice",
         lambda e, o: _val()(dict(e, data=e["dupnames"]), o), ConfigError),
    Case("data-check-dup-names", ["data", "check", "--data", "{dupnames}"], 2, "twice",
         lambda e, o: load_data_config(e["dupnames"]), ConfigError),
    Case("convert-coco-escape", ["data", "convert", "--from", "coco", "{coco_escape}", "--out", "{out}"], 2,
         "'../../secret.jpg' points outside the image folders", lambda e, o: convert("coco", e["coco_escape"], o),
         DataError),
    # --- model files: broken .pt (loads safely, wrong contents), pickles, ONNX graphs that are no detector
    Case("resume-weights-only", ["train", "--resume", "{pt}"], 2, "no training state to resume",
         lambda e, o: train(resume=str(e["pt"])), CheckpointError),
    Case("val-pickled", VAL + ["--weights", "{pickled}"], 2, f"holds {Pickled.__module__}.Pickled, which only unsafe",
         _val("pickled"), CheckpointError),
    Case("val-onnx-not-detector", VAL + ["--weights", "{onnx_not_detector}"], 2,
         "output shape (1, 3, 64, 64) is not a gnv2 detector's", _val("onnx_not_detector"), CheckpointError),
    Case("predict-onnx-not-detector", PREDICT + ["--weights", "{onnx_not_detector}"], 2, "(batch, 4+nc = 6, anchors)",
         _predict("onnx_not_detector"), CheckpointError),
    Case("val-onnx-meta-vs-graph", VAL + ["--weights", "{onnx_meta_320}"], 2,
         "does not match the graph's fixed 64x64 input; re-export", _val("onnx_meta_320"), CheckpointError),
    Case("predict-onnx-meta-vs-graph", PREDICT + ["--weights", "{onnx_meta_320}"], 2, "re-export",
         _predict("onnx_meta_320"), CheckpointError),
    Case("predict-onnx-fixed-imgsz", PREDICT + ["--weights", "{finder64}", "--imgsz", "320"], 2,
         "exported for fixed 64x64 inputs; leave --imgsz out", _predict("finder64", imgsz=320)),
    Case("val-onnx-fixed-imgsz", VAL + ["--weights", "{finder64}", "--imgsz", "320"], 2, "leave --imgsz out",
         _val("finder64", imgsz=320)),
]
for kind in BROKEN_PT:
    CASES += [
        Case(f"val-{kind}", VAL + ["--weights", "{%s}" % kind], 2, f"{kind}.pt: ", _val(kind), CheckpointError),
        Case(f"predict-{kind}", PREDICT + ["--weights", "{%s}" % kind], 2, f"{kind}.pt: ", _predict(kind),
             CheckpointError),
        Case(f"export-{kind}", EXPORT + ["--weights", "{%s}" % kind], 2, f"{kind}.pt: ", _export(kind),
             CheckpointError),
        Case(f"resume-{kind}", ["train", "--resume", "{%s}" % kind], 2, f"{kind}.pt: ",
             lambda e, o, k=kind: train(resume=str(e[k])), CheckpointError),
    ]
CUDA_CASES = [  # a CUDA device on a machine without one: UnsupportedError, exit code 3
    Case("train-device-cuda", TRAIN + ["--device", "cuda:0"], 3, "no CUDA GPU is visible", _train(device="cuda:0"),
         UnsupportedError),
    Case("val-device-cuda", VAL + ["--device", "cuda:0"], 3, "use --device cpu", _val(device="cuda:0"),
         UnsupportedError),
    Case("ablate-device-cuda", ABLATE + ["--device", "cuda"], 3, "no CUDA GPU", _ablate(device="cuda"),
         UnsupportedError),
]
PARAMS = [pytest.param(c, id=c.id) for c in CASES] + [pytest.param(c, id=c.id, marks=NO_GPU) for c in CUDA_CASES]


def _fill(argv, env, out):
    subs = dict({k: str(v) for k, v in env.items()}, out=str(out))
    return [a.format(**subs) if "{" in a else a for a in argv]


def _files(root: Path):
    """Every path under ``root`` but the label caches that indexing a dataset writes beside its labels."""
    return sorted(str(p) for p in root.rglob("*") if not p.name.endswith(".gnv2cache.json"))


def _assert_nothing_written(env, out, before):
    assert not out.exists() or (out.is_dir() and not any(out.iterdir())), sorted(out.rglob("*"))
    assert _files(env["root"]) == before  # no run folder, no file beside the weights, the fixtures as they were
    assert env["afile"].read_text() == ""


@pytest.mark.parametrize("case", PARAMS)
def test_a_bad_input_is_one_line_an_exit_code_and_nothing_written(case, env, tmp_path, capsys):
    out = tmp_path / "out"
    before = _files(env["root"])
    code = main(_fill(case.argv, env, out))
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert "Traceback" not in err and len(lines) == 1, err
    assert lines[0].startswith(f"gnv2 {case.argv[0]}: error: ") and case.fragment in lines[0], lines[0]
    assert "weights_only" not in lines[0]  # torch's advice to unpickle anyway never reaches a user
    assert code == case.code
    _assert_nothing_written(env, out, before)
    if case.api is None:
        return
    with pytest.raises(UserError) as raised:
        case.api(env, out)
    assert type(raised.value) is case.error
    assert lines[0] == f"gnv2 {case.argv[0]}: error: {raised.value}"  # the same words from the API
    assert raised.value.exit_code == code
    _assert_nothing_written(env, out, before)


def test_detector_refuses_an_empty_frame(env):
    detector = gnv2.Detector(env["finder64"])
    for frame in (np.zeros((0, 0, 3), np.uint8), np.zeros((0, 5), np.uint8)):
        with pytest.raises(UserError, match=r"empty frame \(shape \(0, "):
            detector(frame)
    assert detector(np.zeros((1, 1, 3), np.uint8)).boxes.shape[1] == 4  # one pixel is a frame


def test_a_label_path_that_is_a_folder_is_reported_by_check_and_skipped_by_training(env, tmp_path, capsys, caplog):
    from gnv2.datasets.dataset import YoloDataset

    root = tmp_path / "data"
    shutil.copytree(env["data"].parent, root)
    label = root / "labels" / "train" / "00000.txt"
    label.unlink()
    label.mkdir()
    code = main(["data", "check", "--data", str(root / "data.yaml")])
    out = capsys.readouterr().out
    assert code == 1
    assert f"{label}: label path is a folder, not a label file" in out.splitlines()
    assert "label without image" not in out and "1 problems" in out
    cfg = load_data_config(root / "data.yaml")
    dataset = YoloDataset(cfg["train"], cfg["names"], imgsz=64)
    image = str(root / "images" / "train" / "00000.jpg")
    assert image not in dataset.files and len(dataset) == len(cfg["train"]) - 1
    assert dataset.skipped == [(image, f"{label}: label path is a folder, not a label file")]
    assert f"skipping {image}" in caplog.text


def test_a_grid_whose_rows_failed_does_not_call_itself_complexity_only(env, tmp_path):
    def failing(model, data, run_dir, resume=None, **settings):
        raise RuntimeError("simulated out-of-memory")

    def profiler(name, nc=2, imgsz=640):  # numbers are not the point here; counting would cost seconds
        return {"model": name, "nc": nc, "imgsz": imgsz, "params": 3_000_000, "gflops": 8.7, "size_mb": 6.2,
                "layers": 1}

    result = ablate(env["grid"], data=env["data"], out=tmp_path / "grid", train_fn=failing,
                    profiles=ProfileCache(profiler=profiler), log=lambda *_: None)
    assert list(result["outcomes"].values()) == ["failed"]
    report = Path(result["report"]).read_text()
    assert "not trained: 1 of 1 runs failed" in report and "complexity only" not in report
