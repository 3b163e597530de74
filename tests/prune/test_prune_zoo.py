"""Every zoo model family prunes (gnv2.prune on Torch-Pruning) and still runs forward and backward with the
same output shapes, and its definition with the recorded ``widths`` rebuilds the same model; or it is
refused in one line naming the module. One scale per family file: scales share their modules."""

import json

import pytest
import torch

from gnv2.models import build_model
from gnv2.models.profile import count_gflops
from gnv2.models.widths import apply_widths, changed_widths
from gnv2.models.zoo import model_from_config
from gnv2.prune import prune_model
from gnv2.utils.errors import ConfigError

FAMILIES = ["yolov8n", "yolov5n", "yolov10n", "gnv2", "yolov8s-ghostnetv2", "yolov8s-ghostnetv2-cbam-adown",
            "yolov8s-ghostnetv2-cbam-rfcaconv", "yolov8s-ghostnetv2-eca", "yolov8s-ghostnetv2-ese",
            "yolov8s-ghostnetv2-mhsa", "yolov8s-ghostnetv2-cbam", "yolov8s-efficientnet", "yolov8s-vanillanet"]
SIZE = 64


def raw(model, x):
    out = model.train()(x)
    return out["one2many"] if isinstance(out, dict) else out


@pytest.mark.slow
@pytest.mark.parametrize("name", FAMILIES)
def test_zoo_model_prunes_and_still_trains(name):
    torch.manual_seed(0)
    model = build_model(name, names=["person", "cow"])
    x = torch.rand(2, 3, SIZE, SIZE)
    shapes = [t.shape for t in raw(model, x)]
    before = count_gflops(model, SIZE)
    try:
        ratio = prune_model(model, 0.8, count_size=SIZE)
    except ConfigError as e:  # refused: one line naming the module
        assert "\n" not in str(e) and "cannot prune" in str(e) and ".py:" in str(e)
        return
    assert ratio < 1.0 and count_gflops(model, SIZE) < before
    outputs = raw(model, x)
    assert [t.shape for t in outputs] == shapes
    sum(t.sum() for t in outputs).backward()
    assert any(p.grad is not None and bool(p.grad.abs().sum() > 0) for p in model.parameters())
    widths = model.yaml["widths"]
    assert widths and all(isinstance(v, dict) and len(v) == 1 for v in widths.values())
    for spec in widths.values():  # widths rounded to 8, except where a layer keeps its own (head outputs, DW)
        if "bn" in spec:
            assert spec["bn"] % 8 == 0 or spec["bn"] < 8
    rebuilt = model_from_config(json.loads(json.dumps(model.yaml)), names=model.names)
    rebuilt.load_state_dict(model.state_dict())
    model.eval(), rebuilt.eval()
    with torch.no_grad():
        assert torch.equal(model(x), rebuilt(x))


def test_head_outputs_dfl_and_one2one_copy_are_left_alone():
    torch.manual_seed(0)
    model = build_model("yolov10n", names=["person", "cow"])
    fresh = build_model("yolov10n", names=["person", "cow"])
    prune_model(model, 0.8, count_size=SIZE)
    changed = changed_widths(model, fresh)
    assert changed
    assert any(k.startswith("layers.23.cv2.") for k in changed)  # the head's inner widths did shrink ...
    assert not [k for k in changed if ".dfl" in k]
    head = model.head  # ... its outputs, both branches', did not
    for box, cls in ((head.cv2, head.cv3), (head.one2one_cv2, head.one2one_cv3)):
        assert [b[-1].out_channels for b in box] == [64] * 3 and [b[-1].out_channels for b in cls] == [2] * 3
    # the one-to-one copy reads the neck maps the one-to-many branch reads: the same input widths
    assert [b[0].conv.in_channels for b in head.one2one_cv2] == [b[0].conv.in_channels for b in head.cv2]


def test_bad_widths_are_one_config_error():
    model = build_model("yolov8n", names=["a"])
    with pytest.raises(ConfigError, match="no module 'layers.99.conv'"):
        apply_widths(model, {"layers.99.conv": {"conv": [3, 8, 1]}})
    with pytest.raises(ConfigError, match="whole numbers"):
        apply_widths(model, {"layers.0.conv": {"conv": [3, -8, 1]}})
    with pytest.raises(ConfigError, match="not a bn layer"):
        apply_widths(model, {"layers.0.conv": {"bn": 8}})
