"""The one loader: a module, a zoo name, a model YAML, a gnv2 .pt, an .onnx, an .engine -> a model or a
runner with the names, stride and trained size everything downstream uses."""

import pytest
import torch

from gnv2.models import build_model
from gnv2.models.zoo import MODELS_DIR
from gnv2.runtime.loader import load_model, open_backend, open_predictor
from gnv2.train.checkpoint import build_checkpoint, save_checkpoint
from gnv2.utils.errors import ConfigError, UserError

NAMES = ["person", "cow"]


@pytest.fixture(scope="module")
def trained_pt(tmp_path_factory):
    """A weights file as a training run leaves it: its config says it trained at 96 px."""
    model = build_model("yolov8n", nc=2, names=NAMES)
    ck = build_checkpoint(model, config={"imgsz": 96, "epochs": 1})
    return save_checkpoint(ck, tmp_path_factory.mktemp("loader") / "best.pt"), model


def test_every_model_spec_gives_a_model_and_only_a_checkpoint_a_trained_size(trained_pt):
    path, model = trained_pt
    from_pt = load_model(path)
    assert from_pt.path == path and from_pt.imgsz == 96 and from_pt.model.names == NAMES
    assert all(torch.equal(a, b) for a, b in zip(from_pt.model.state_dict().values(), model.state_dict().values()))
    zoo = load_model("yolov8n", names=NAMES)
    assert (zoo.path, zoo.imgsz, zoo.model.nc, zoo.model.names) == (None, None, 2, NAMES)
    yaml = load_model(str(MODELS_DIR / "yolov8.yaml"))
    assert yaml.model.nc == 80 and yaml.model.stride.tolist() == [8.0, 16.0, 32.0]
    assert load_model(model).model is model


def test_a_module_or_checkpoint_of_other_classes_is_refused_for_a_dataset(trained_pt):
    path, model = trained_pt
    with pytest.raises(ConfigError, match="model has 2 classes but the data has 3"):
        load_model(path, names=["a", "b", "c"])
    with pytest.raises(UserError, match="holds no PyTorch model"):
        load_model("model.onnx")


def test_backends_and_predictors_report_the_checkpoints_size_and_names(trained_pt, tmp_path):
    path, _ = trained_pt
    backend = open_backend(path)
    assert backend.meta["imgsz"] == [96, 96] and backend.meta["names"] == NAMES
    assert backend.run(torch.zeros(1, 3, 96, 96).numpy()).shape == (1, 6, 12 * 12 + 6 * 6 + 3 * 3)
    predictor, names, imgsz, end2end = open_predictor(path, "cpu")
    assert (names, imgsz, end2end) == (NAMES, 96, False) and not predictor.training
    with pytest.raises(UserError, match="expected .onnx, .engine or .pt"):
        open_backend(tmp_path / "model.tflite")
    with pytest.raises(UserError, match=r"expected a \.pt, \.onnx or OpenVINO \.xml"):
        open_predictor(tmp_path / "model.engine", "cpu")


def test_the_torch_backend_runs_channels_last_with_the_models_outputs(trained_pt):
    """A speed choice only: the backend hands its model a channels-last batch, and the outputs are the
    model's own to float rounding."""
    import numpy as np

    path, model = trained_pt
    backend = open_backend(path)
    layouts = []
    backend.model.register_forward_pre_hook(
        lambda _m, args: layouts.append(args[0].is_contiguous(memory_format=torch.channels_last)))
    x = np.random.default_rng(0).random((1, 3, 96, 96), dtype=np.float32)
    out = backend.run(x)
    with torch.no_grad():
        ref = model.eval()(torch.from_numpy(x))
    ref = (ref[0] if isinstance(ref, (list, tuple)) else ref).numpy()
    assert layouts == [True]
    assert out.shape == ref.shape and np.allclose(out, ref, rtol=1e-4, atol=1e-3)
