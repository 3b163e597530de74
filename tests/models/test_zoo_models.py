"""Every model YAML of the zoo (one name per file, the smallest scale of scaled families) against the model
contract: training reaches every parameter, eval decodes the right number of anchors, and the fused eval model
exports to ONNX and runs in onnxruntime with PyTorch's numbers."""

import copy
import io
import warnings

import numpy as np
import pytest
import torch

from gnv2 import build_model
from gnv2.models import list_models, resolve
from zoo_testing import one_torch_thread, randomize_bn  # noqa: F401



def one_name_per_yaml():
    """The first zoo name of each model YAML (e.g. yolov8n for yolov8.yaml; gnv2 is its file's second name)."""
    names = {}
    for name in list_models():
        names.setdefault(resolve(name)[0], name)
    return list(names.values())


ZOO = one_name_per_yaml()


def test_zoo_covers_every_yaml_and_the_paper_tables():
    from gnv2.ablate.grid import PAPER_GRID, load_grid
    from gnv2.models.zoo import MODELS_DIR

    assert len(ZOO) == len(list(MODELS_DIR.glob("*.yaml"))) - 1  # every file but aliases.yaml
    known = set(list_models())
    assert all(r.model in known for t in load_grid(PAPER_GRID).tables for r in t.rows)
    assert resolve("gnv2")[0] == resolve("yolov8s-ghostnetv2-cbam-scdown")[0]


@pytest.fixture(scope="module")
def zoo():
    """Each zoo model built once for this module (nc=2)."""
    cache = {}

    def get(name):
        if name not in cache:
            torch.manual_seed(0)
            cache[name] = build_model(name, nc=2)
        return cache[name]

    return get


def train_maps(out):
    return out["one2many"] + out["one2one"] if isinstance(out, dict) else out


@pytest.mark.parametrize("name", ZOO)
def test_train_forward_backward_reaches_every_parameter(zoo, name):
    model = zoo(name).train()
    model.zero_grad()
    out = model(torch.rand(2, 3, 64, 64))
    maps = train_maps(out)
    assert isinstance(out, dict) == model.end2end
    assert [tuple(m.shape) for m in maps[:3]] == [(2, 66, 8, 8), (2, 66, 4, 4), (2, 66, 2, 2)]
    sum(m.float().square().mean() for m in maps).backward()
    missing = [n for n, p in model.named_parameters()
               if p.requires_grad and (p.grad is None or not p.grad.abs().sum() > 0)]
    assert not missing, missing[:5]


@pytest.mark.parametrize("name", ZOO)
def test_eval_output_at_320_and_shape_at_640(zoo, name):
    model = zoo(name).eval()
    with torch.no_grad():
        y = model(torch.rand(1, 3, 320, 320))
    assert y.shape == (1, 4 + 2, 40 * 40 + 20 * 20 + 10 * 10)
    assert torch.isfinite(y).all() and (y[:, 4:] >= 0).all() and (y[:, 4:] <= 1).all() and (y[:, 2:4] >= 0).all()
    meta = copy.deepcopy(model).to("meta")  # shapes only: 640 without the compute
    meta.head.stride = model.head.stride.clone()
    with torch.no_grad():
        assert meta(torch.zeros(1, 3, 640, 640, device="meta")).shape == (1, 6, 8400)


@pytest.mark.parametrize("name", ZOO)
def test_fused_eval_model_onnx_matches_pytorch(zoo, name):
    import onnxruntime as ort

    model = randomize_bn(copy.deepcopy(zoo(name))).eval().fuse()
    x = torch.rand(1, 3, 64, 64)
    buf = io.BytesIO()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # tracer warnings about shape-dependent Python values
        torch.onnx.export(model, (x,), buf, opset_version=17, dynamo=False, input_names=["images"], output_names=["y"])
    session = ort.InferenceSession(buf.getvalue(), providers=["CPUExecutionProvider"])
    got = session.run(None, {"images": x.numpy()})[0]
    with torch.no_grad():
        want = model(x).numpy()
    assert got.shape == want.shape == (1, 6, 84)
    # scores within 1e-4; boxes are hundreds of pixels, where one float32 step is 3e-5: allow 1e-6 relative on top
    assert np.abs(got[:, 4:] - want[:, 4:]).max() < 1e-4
    np.testing.assert_allclose(got[:, :4], want[:, :4], rtol=1e-6, atol=1e-4)


@pytest.mark.parametrize("name", ZOO)
def test_weights_round_trip_without_pickle(zoo, name, tmp_path):
    from gnv2.models.io import load_weights, save_weights

    model = randomize_bn(copy.deepcopy(zoo(name))).eval()
    path = save_weights(model, tmp_path / "w.pt", half=False)
    loaded, ckpt = load_weights(path)
    x = torch.rand(1, 3, 64, 64)
    with torch.no_grad():
        assert torch.equal(loaded(x), model(x))
    assert ckpt["model_name"] == name and loaded.end2end == model.end2end
