"""``gnv2 export --format onnx-opencv``: every zoo model of Table 6 and GNV2 loads in OpenCV's DNN module
(the distribution's, as a C++ program links it, and the venv's current one) and computes what onnxruntime
computes on the same file and input.

Tolerance, as gnv2's parity checks hold FP32 exports: scores within 1e-4 of the other run; boxes (pixels,
where 1e-4 is a few float32 ulps) within 1e-4 or within twice PyTorch's own float32 error of the exact answer
(the model run in float64), each runtime on its own: two float32 runtimes may round apart by more than one
of them errs, so neither is judged against the other's rounding.
"""

import json
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import onnxruntime as ort
import pytest
import torch
import yaml

from export_helpers import one_torch_thread_per_module, run_cli  # noqa: F401 (autouse fixture)
from gnv2.export.exporter import export
from gnv2.export.images import sample_frames, shared_coco256
from gnv2.export.opencv import opencv_model, sidecar_path, swap_attention
from gnv2.export.parity import FP32_TOL, signal_weights
from gnv2.models import build_model
from gnv2.models.yolov10 import PSA
from gnv2.runtime.backends import deploy_copy
from gnv2.runtime.detector import preprocess
from opencv_helpers import REPO, run_system_opencv, system_opencv_python

IMGSZ = 320
TABLE6 = REPO / "gnv2" / "configs" / "ablation" / "table6.yaml"
MODELS = list(dict.fromkeys([row["model"] for row in yaml.safe_load(TABLE6.read_text())["rows"]] + ["gnv2"]))


@dataclass
class Exported:
    path: Path
    onnxruntime: np.ndarray
    torch32: np.ndarray
    exact_boxes: np.ndarray  # the box rows of the plain model run in float64: what each runtime is judged against
    form_f64_diff: float  # |OpenCV form - plain model|, both in float64 (at 64 px): the rewrite's maths error

    @property
    def torch_f32_box_error(self):
        """|torch fp32 - torch fp64| on boxes: float32's own noise on this input."""
        return float(np.abs(self.torch32[:, :4].astype(np.float64) - self.exact_boxes).max())

    def box_bound(self):
        return max(FP32_TOL, 2 * self.torch_f32_box_error)


@pytest.fixture(scope="module")
def input_tensor():
    """One real frame letterboxed as gnv2 does (coco256), else a fixed random tensor."""
    if shared_coco256() is None:
        return torch.rand(1, 3, IMGSZ, IMGSZ, generator=torch.Generator().manual_seed(0))
    frames, source = sample_frames(1)
    assert source == "coco256"
    return preprocess(frames, IMGSZ)[0]


@pytest.fixture(scope="module")
def exported(tmp_path_factory, input_tensor):
    """name -> Exported, each model exported once (random weights with signal, fixed seed)."""
    folder, cache = tmp_path_factory.mktemp("opencv_exports"), {}

    def get(name):
        if name not in cache:
            model = signal_weights(build_model(name), seed=0)
            path = export(model, "onnx-opencv", imgsz=IMGSZ, out=folder / f"{name}.onnx", parity=False)
            x, small = input_tensor, torch.nn.functional.interpolate(input_tensor, size=64).double()
            with torch.no_grad():
                plain = deploy_copy(model)
                ref32 = plain(x).numpy()
                ref64 = plain.double()(x.double()).numpy()
                form_diff = (deploy_copy(opencv_model(model)).double()(small) - plain(small)).abs().max()
            session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
            cache[name] = Exported(path, session.run(None, {"images": x.numpy()})[0], ref32, ref64[:, :4],
                                   float(form_diff))
        return cache[name]

    return get


def assert_matches(out, ref, rec, what):
    assert out is not None and out.shape == ref.shape, f"{what}: output {getattr(out, 'shape', None)} vs {ref.shape}"
    out = out.astype(np.float64)
    scores = float(np.abs(out[:, 4:] - ref[:, 4:].astype(np.float64)).max())
    boxes = float(np.abs(out[:, :4] - rec.exact_boxes).max())
    print(f"{what}: max |diff| scores {scores:.3g}; boxes {boxes:.3g} px from float64 "
          f"(bound {rec.box_bound():.3g} = max(1e-4, 2 x torch fp32 error {rec.torch_f32_box_error:.3g}))")
    assert scores <= FP32_TOL, f"{what}: scores differ by {scores:.3g}"
    assert boxes <= rec.box_bound(), f"{what}: boxes {boxes:.3g} px from the float64 answer"


@pytest.mark.parametrize("name", MODELS)
def test_opencv_form_is_the_plain_model_and_onnxruntime_runs_it(name, exported):
    rec = exported(name)
    assert rec.form_f64_diff < 1e-9  # same function: only float32 rounding may tell the graphs apart
    assert rec.torch32[:, 4:].std() > 1e-3, "outputs must depend on the image for the check to mean anything"
    assert_matches(rec.onnxruntime, rec.torch32, rec, f"{name} onnxruntime vs PyTorch")


@pytest.mark.parametrize("name", MODELS)
def test_distribution_opencv_loads_and_matches_onnxruntime(name, exported, input_tensor, tmp_path):
    python, version = system_opencv_python()
    rec = exported(name)
    outputs, status, _ = run_system_opencv(python, input_tensor.numpy(), [rec.path], tmp_path)
    assert status[str(rec.path)] == "ok", f"OpenCV {version} refused {name}: {status[str(rec.path)]}"
    assert_matches(outputs[str(rec.path)], rec.onnxruntime, rec, f"{name} OpenCV {version} vs onnxruntime")


@pytest.mark.parametrize("name", MODELS)
def test_venv_opencv_loads_and_matches_onnxruntime(name, exported, input_tensor):
    rec = exported(name)
    net = cv2.dnn.readNetFromONNX(str(rec.path))
    net.setInput(input_tensor.numpy())
    assert_matches(net.forward(), rec.onnxruntime, rec, f"{name} OpenCV {cv2.__version__} vs onnxruntime")


def test_yolov10_attention_alone_matches_in_distribution_opencv(tmp_path):
    """The attention in isolation: OpenCV 4.5/4.6 once folded a Mul after a two-input MatMul into it wrongly,
    an error random-weight full models barely show (their attention contributes little)."""
    python, version = system_opencv_python()
    module = torch.nn.Sequential(torch.nn.Conv2d(256, 256, 1), PSA(256, 256))
    signal_weights(module)
    for m in module.modules():
        if hasattr(m, "fuse") and m is not module:
            m.fuse()
    swap_attention(module)
    x = torch.randn(1, 256, 10, 10, generator=torch.Generator().manual_seed(0))
    path = tmp_path / "psa.onnx"
    torch.onnx.export(module.eval(), x, str(path), dynamo=False, opset_version=17, input_names=["images"])
    with torch.no_grad():
        ref = module.double()(x.double()).numpy()
    outputs, status, _ = run_system_opencv(python, x.numpy(), [path], tmp_path)
    assert status[str(path)] == "ok", status
    err = float(np.abs(outputs[str(path)] - ref).max())
    print(f"PSA alone, OpenCV {version} vs float64: {err:.3g} (values up to {np.abs(ref).max():.3g})")
    assert err < 1e-4


def test_sidecar_holds_what_the_cpp_example_reads(exported):
    rec = exported("yolov10n")
    side = json.loads(sidecar_path(rec.path).read_text())
    assert side["imgsz"] == IMGSZ and side["end2end"] == 1 and len(side["names"]) == 80
    fs = cv2.FileStorage(str(sidecar_path(rec.path)), cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_FORMAT_JSON)
    names = fs.getNode("names")
    assert [names.at(i).string() for i in range(names.size())] == side["names"]
    assert int(fs.getNode("imgsz").real()) == IMGSZ


@pytest.mark.parametrize("flags, says", [(["--nms"], "NonMaxSuppression"), (["--dynamic"], "static shapes"),
                                         (["--batch", 2], "batch 1 only")])
def test_onnx_opencv_refuses_what_opencv_cannot_run(flags, says, tmp_path, capsys):
    code, out, err = run_cli(["export", "--weights", "yolov8n", "--format", "onnx-opencv", "--imgsz", 64, *flags,
                              "--out", tmp_path / "x.onnx"], capsys)
    assert code != 0 and says in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "x.onnx").exists()
