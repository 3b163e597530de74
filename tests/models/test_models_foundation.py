"""YOLOv8 / YOLOv5u reproduced to the parameter, the DSL's errors, and the model's train/eval/fuse contract."""

import json
import subprocess
import sys

import pytest
import torch

from gnv2 import build_model
from gnv2.models.profile import profile_model
from gnv2.utils.errors import ConfigError

# Public figures of the reference implementation (thop, 640x640, eval mode, unfused).
REFERENCE = {
    "yolov8n": (3_157_200, 3_011_238, 8.858, 8.195),
    "yolov8s": (11_166_560, 11_136_374, 28.817, 28.649),
    "yolov8m": (25_902_640, 25_857_478, 79.320, 79.069),
    "yolov5n": (2_654_816, 2_508_854, 7.840, 7.178),
    "yolov5s": (9_153_152, 9_122_966, 24.213, 24.045),
}


@pytest.mark.parametrize("name", sorted(REFERENCE))
@pytest.mark.parametrize("nc", [80, 2])
def test_params_and_gflops_match_reference(name, nc):
    p80, p2, g80, g2 = REFERENCE[name]
    r = profile_model(name, nc=nc, imgsz=640)
    assert r["params"] == (p80 if nc == 80 else p2)
    ref = g80 if nc == 80 else g2
    assert abs(r["gflops"] - ref) / ref < 0.005, (r["gflops"], ref)


def test_cli_profile_json_and_size():
    out = subprocess.run([sys.executable, "-m", "gnv2", "profile", "yolov8s", "--nc", "2", "--json"],
                         capture_output=True, text=True, check=True).stdout
    r = json.loads(out.strip().splitlines()[-1])
    assert set(r) == {"model", "nc", "imgsz", "params", "gflops", "size_mb", "layers"}
    assert r["params"] == 11_136_374
    assert 22.0 < r["size_mb"] < 23.0


@pytest.mark.parametrize("argv", [["nosuchmodel"], ["yolov8n", "--nc", "0"], ["yolov8n", "--imgsz", "100"]])
def test_cli_profile_bad_arguments_exit_2_with_one_line(argv):
    p = subprocess.run([sys.executable, "-m", "gnv2", "profile", *argv], capture_output=True, text=True)
    assert p.returncode == 2
    assert len(p.stderr.strip().splitlines()) == 1 and "error" in p.stderr


@pytest.fixture(scope="module")
def yolov8n():
    torch.manual_seed(0)
    return build_model("yolov8n", nc=2)


@pytest.mark.parametrize("size,anchors", [(640, 8400), (320, 2100)])
def test_eval_output_shape(yolov8n, size, anchors):
    with torch.no_grad():
        y = yolov8n.eval()(torch.rand(1, 3, size, size))
    assert y.shape == (1, 4 + 2, anchors)
    assert (y[:, 4:] >= 0).all() and (y[:, 4:] <= 1).all()


def test_non_square_input_and_strides(yolov8n):
    assert yolov8n.stride.tolist() == [8.0, 16.0, 32.0]
    with torch.no_grad():
        y = yolov8n.eval()(torch.rand(1, 3, 480, 640))
    assert y.shape == (1, 6, 60 * 80 + 30 * 40 + 15 * 20)
    yolov8n.train()
    maps = yolov8n(torch.rand(1, 3, 480, 640))
    assert [tuple(m.shape) for m in maps] == [(1, 66, 60, 80), (1, 66, 30, 40), (1, 66, 15, 20)]


def test_decoded_boxes_are_the_dfl_expectation_around_each_anchor_in_input_pixels(yolov8n):
    """Eval output, recomputed by hand from the head's raw maps: per level and cell, each side's distance is
    the softmax expectation over 16 bins (0..15 cells), measured from the cell centre, times the stride."""
    head = yolov8n.eval().head
    feats = []
    hook = head.register_forward_pre_hook(lambda m, inp: feats.extend(inp[0]))
    with torch.no_grad():
        y = yolov8n(torch.rand(2, 3, 320, 256))
        maps = head.forward_maps(feats, head.cv2, head.cv3)
    hook.remove()
    boxes, scores = [], []
    for m, s in zip(maps, (8, 16, 32)):
        b, _, h, w = m.shape
        dist = m[:, :64].view(b, 4, 16, h * w).softmax(2).mul(torch.arange(16.0).view(1, 1, 16, 1)).sum(2)
        gy, gx = torch.meshgrid(torch.arange(h) + 0.5, torch.arange(w) + 0.5, indexing="ij")
        ax, ay = gx.reshape(-1), gy.reshape(-1)
        x1, y1, x2, y2 = ax - dist[:, 0], ay - dist[:, 1], ax + dist[:, 2], ay + dist[:, 3]
        boxes.append(torch.stack(((x1 + x2) / 2, (y1 + y2) / 2, x2 - x1, y2 - y1), 1) * s)
        scores.append(m[:, 64:].reshape(b, -1, h * w).sigmoid())
    torch.testing.assert_close(y[:, :4], torch.cat(boxes, 2), atol=1e-3, rtol=1e-5)
    torch.testing.assert_close(y[:, 4:], torch.cat(scores, 2))
    assert y.shape[-1] == 40 * 32 + 20 * 16 + 10 * 8  # every cell of the 256-wide, 320-high input, once
    assert torch.equal(y, head.decode(maps))  # the eval route (box and class maps apart) = decoding the joined maps


def test_fuse_keeps_outputs():
    torch.manual_seed(1)
    model = build_model("yolov8n", nc=3)
    # give BN non-trivial statistics so that folding matters
    model.train()
    with torch.no_grad():
        for _ in range(2):
            model(torch.rand(2, 3, 128, 128))
    model.eval()
    x = torch.rand(1, 3, 256, 256)
    with torch.no_grad():
        before = model(x)
        after = model.fuse()(x)
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in model.modules())
    rel = (after - before).abs().max() / before.abs().max()
    assert rel < 1e-4, rel


def test_backward_reaches_every_parameter(yolov8n):
    yolov8n.train()
    yolov8n.zero_grad()
    maps = yolov8n(torch.rand(2, 3, 128, 128))
    sum(m.float().pow(2).mean() for m in maps).backward()
    missing = [n for n, p in yolov8n.named_parameters() if p.requires_grad and (p.grad is None or not p.grad.abs().sum() > 0)]
    assert not missing, missing[:5]


def test_names_and_nc():
    m = build_model("yolov5n", names=["person", "cow"])
    assert m.nc == 2 and m.names == ["person", "cow"] and m.head.no == 2 + 64


def test_yaml_path_builds_same_model(tmp_path):
    from gnv2.models.zoo import MODELS_DIR

    path = tmp_path / "my-yolov8s.yaml"
    path.write_text((MODELS_DIR / "yolov8.yaml").read_text() + "\nscale: s\n")
    assert profile_model(str(path), nc=80)["params"] == 11_166_560


MINIMAL = """nc: 2
backbone:
  - [-1, 1, Conv, [16, 3, 2]]
  - [-1, 1, Conv, [32, 3, 2]]
  - [-1, 1, Conv, [32, 3, 2]]
  - [-1, 1, Conv, [64, 3, 2]]
  - [-1, 1, Conv, [64, 3, 2]]
head:
  - [[2, 3, 4], 1, Detect, [nc]]
"""


def test_minimal_yaml_builds(tmp_path):
    path = tmp_path / "tiny.yaml"
    path.write_text(MINIMAL)
    m = build_model(str(path))
    assert m.stride.tolist() == [8.0, 16.0, 32.0]


@pytest.mark.parametrize(
    "edit,expect",
    [
        (lambda t: t.replace("[-1, 1, Conv, [32, 3, 2]]\n  - [-1, 1, Conv, [64", "[-1, 1, Bogus, [32, 3, 2]]\n  - [-1, 1, Conv, [64"), ["row 2", "unknown module 'Bogus'", ":5"]),
        (lambda t: t.replace("[[2, 3, 4], 1, Detect", "[[2, 3, 9], 1, Detect"), ["row 5", "points forward"]),
        (lambda t: t.replace("nc: 2\n", ""), ["missing key 'nc'"]),
        (lambda t: t.replace("head:\n  - [[2, 3, 4], 1, Detect, [nc]]\n", ""), ["missing key 'head'"]),
        (lambda t: t.replace("[-1, 1, Conv, [16, 3, 2]]", "[-1, 1, Conv]"), ["row 0", "expected [from, repeats, module, args]"]),
    ],
)
def test_malformed_yaml_names_file_row_and_problem(tmp_path, edit, expect):
    path = tmp_path / "broken.yaml"
    path.write_text(edit(MINIMAL))
    with pytest.raises(ConfigError) as e:
        build_model(str(path))
    msg = str(e.value)
    assert str(path) in msg
    for piece in expect:
        assert piece in msg, msg
