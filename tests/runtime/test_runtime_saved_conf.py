"""The best-F1 confidence saved with trained weights is Detector's default threshold, for the .pt and for its
ONNX export (metadata ``conf``); an explicit ``conf`` still wins, and weights without one keep 0.25."""

import numpy as np
import pytest
import torch

from gnv2.export.exporter import export
from gnv2.models import build_model
from gnv2.models.io import save_weights
from gnv2.runtime.detector import Detector
from gnv2.utils.defaults import load_deploy_defaults
from gnv2.runtime.metadata import read_metadata

SAVED = 0.3713


@pytest.fixture(scope="module")
def weights(tmp_path_factory):
    torch.manual_seed(0)
    model = build_model("yolov8n", nc=2, names=["person", "cow"])
    folder = tmp_path_factory.mktemp("conf")
    return save_weights(model, folder / "tuned.pt", extra={"conf": SAVED}), save_weights(model, folder / "plain.pt")


def test_pt_and_onnx_default_to_the_saved_conf(weights, tmp_path):
    tuned, plain = weights
    onnx = export(tuned, "onnx", imgsz=64, out=tmp_path / "tuned.onnx", parity=False, log=lambda line: None)
    assert read_metadata(onnx)["conf"] == SAVED
    for path in (tuned, onnx):
        assert Detector(path).conf == SAVED
        assert Detector(path, conf=0.6).conf == 0.6  # the caller's value wins
    plain_onnx = export(plain, "onnx", imgsz=64, out=tmp_path / "plain.onnx", parity=False, log=lambda line: None)
    assert read_metadata(plain_onnx)["conf"] is None
    assert Detector(plain).conf == Detector(plain_onnx).conf == load_deploy_defaults()["conf"] == 0.25


def test_the_saved_conf_is_the_threshold_applied(weights):
    """Three raw candidates scoring 0.2, 0.5 and 0.37 (just under the saved 0.3713): only 0.5 survives."""
    tuned, _ = weights
    raw = np.zeros((1, 4 + 2, 3), np.float32)
    raw[0, :4] = [[10, 30, 50], [10, 30, 50], [4, 4, 4], [4, 4, 4]]  # xywh, far apart: NMS keeps each
    raw[0, 4] = [0.2, 0.5, 0.37]
    (kept,) = Detector(tuned).postprocess(raw, 1)
    assert np.allclose(kept[:, 4], [0.5])
    (kept,) = Detector(tuned, conf=0.1).postprocess(raw, 1)
    assert np.allclose(np.sort(kept[:, 4]), [0.2, 0.37, 0.5])
