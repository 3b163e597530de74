"""A reference YOLOv10 checkpoint's own ``end2end`` decides its decoding, and ``convert`` keeps its trained size.

The reference (8.4) saves ``end2end: False`` in train_args for YOLOv10 runs it decodes with the one-to-many
branch plus NMS; with True (or nothing said) it decodes the one-to-one branch by top-k, as gnv2's own do."""

import json

import numpy as np
import pytest
import torch
from reference_layout import write_reference_checkpoint

from gnv2.cli import main
from gnv2.models import build_model
from gnv2.models.io import read_checkpoint, save_weights
from gnv2.runtime.backends import OnnxBackend
from gnv2.runtime.detector import Detector, preprocess
from gnv2.runtime.loader import load_model, open_backend, open_predictor
from gnv2.runtime.nms import postprocess
from gnv2.train.loss import DualAssignmentLoss, build_loss
from gnv2.train.val_loss import PredictWithMaps
from gnv2.utils.errors import CheckpointError

NAMES = ["cow", "calf"]
CONF, IOU, MAX_DET = 0.001, 0.7, 300
DEFAULT_HYP = dict(box=7.5, cls=0.5, dfl=1.5, tal_topk=10, tal_alpha=0.5, tal_beta=6.0, o2o_anneal=0.25)


@pytest.fixture(scope="module")
def source():
    """A yolov10n (FP16-exact weights, as the file stores them) whose class scores reach past conf 0.001."""
    torch.manual_seed(0)
    model = build_model("yolov10n", names=NAMES)
    with torch.no_grad():  # class logits from -4 to 0 on both branches
        for seq in [*model.head.cv3, *model.head.one2one_cv3]:
            seq[-1].bias.uniform_(-4.0, 0.0)
    return model.half().float().eval()


@pytest.fixture(scope="module")
def frame():
    return np.random.default_rng(1).integers(0, 256, (96, 128, 3), dtype=np.uint8)


def branch_outputs(model, x):
    """(one-to-many, one-to-one) decoded outputs of the source model's head, computed here from its branches."""
    feats = []
    hook = model.head.register_forward_pre_hook(lambda m, inp: feats.extend(inp[0]))
    with torch.no_grad():
        model(x)
        hook.remove()
        head = model.head
        return (head.decode(head.forward_maps(feats, head.cv2, head.cv3)),
                head.decode(head.forward_maps(feats, head.one2one_cv2, head.one2one_cv3)))


def converted(source, tmp_path, **train_args):
    ref = write_reference_checkpoint(source, tmp_path / "yolov10n.pt", extra={"train_args": train_args})
    out = tmp_path / "gnv2.pt"
    assert main(["convert", str(ref), "--out", str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def one_to_many_file(source, tmp_path_factory):
    return converted(source, tmp_path_factory.mktemp("o2m"), imgsz=128, end2end=False)


def assert_same(dets, want):
    """Equal detections, in box order (scores a rounding apart may trade places in the score order)."""
    got, want = np.asarray(dets, np.float32), want.numpy()
    assert got.shape == want.shape
    order = lambda d: d[np.lexsort(np.round(d[:, 3::-1], 1).T)]  # noqa: E731
    np.testing.assert_allclose(order(got), order(want), atol=1e-3, rtol=1e-4)


def test_end2end_false_decodes_one_to_many_with_nms(source, frame, one_to_many_file):
    out = one_to_many_file
    assert json.loads(read_checkpoint(out)["model_cfg"])["end2end"] is False
    loaded = load_model(out)
    assert loaded.model.end2end is False and loaded.imgsz == 128
    x, _ = preprocess([frame], 128)
    one2many, one2one = branch_outputs(source, x)
    assert (one2many - one2one).abs().max() > 0.01  # the branches differ: which one decodes matters
    with torch.no_grad():
        raw = loaded.model(x)
    torch.testing.assert_close(raw, one2many, atol=1e-5, rtol=1e-5)  # eval output: the one-to-many branch
    want = postprocess(one2many, conf=CONF, iou=IOU, max_det=MAX_DET, end2end=False)[0]
    topk = postprocess(one2one, conf=CONF, iou=IOU, max_det=MAX_DET, end2end=True)[0]
    assert 0 < len(want) < len(topk)  # NMS leaves fewer boxes than the one-to-one top-k
    det = Detector(out, conf=CONF, iou=IOU, max_det=MAX_DET)  # the fused deploy copy keeps the one-to-many branch
    assert det.end2end is False and det.imgsz == 128
    ran = det.backend.run(x.numpy())
    # the backend runs the one-to-many branch (the branches differ by > 0.01, checked above) ...
    torch.testing.assert_close(torch.from_numpy(ran), one2many, atol=1e-5, rtol=1e-5)
    # ... and the Detector decodes it by NMS. Compared on the backend's own output: NMS over this random
    # head's 336 overlapping boxes is chaotic (outputs moved by a relative 1e-7 keep 52-59 boxes, not 64),
    # so a deploy copy's other rounding (fused BN, channels-last) must not decide the test
    assert_same(det.postprocess(ran, 1)[0], postprocess(torch.from_numpy(ran), conf=CONF, iou=IOU,
                                                        max_det=MAX_DET, end2end=False)[0])
    _, _, size, end2end = open_predictor(out, "cpu")  # what validate decodes with
    assert (size, end2end) == (128, False)
    decoded, maps = PredictWithMaps(loaded.model)(x)  # training's validation: same branch, dual loss for both
    torch.testing.assert_close(decoded, one2many, atol=1e-5, rtol=1e-5)
    assert set(maps) == {"one2many", "one2one"}
    assert isinstance(build_loss(loaded.model, DEFAULT_HYP), DualAssignmentLoss)


def test_end2end_false_survives_onnx_export(source, one_to_many_file, tmp_path):
    from gnv2.export import export

    onnx = export(str(one_to_many_file), format="onnx", out=tmp_path / "m.onnx", progress=False, log=lambda *a: None)
    backend = OnnxBackend(onnx)
    assert backend.meta["end2end"] is False and list(backend.meta["imgsz"]) == [128, 128]  # default: trained size
    x = torch.rand(1, 3, 128, 128)
    one2many, _ = branch_outputs(source, x)
    torch.testing.assert_close(torch.from_numpy(backend.run(x.numpy())), one2many, atol=1e-3, rtol=1e-3)


@pytest.mark.parametrize("flag", [True, None])
def test_end2end_true_or_unsaid_keeps_one_to_one_topk(source, frame, tmp_path, flag):
    args = {"imgsz": 128} if flag is None else {"imgsz": 128, "end2end": flag}
    out = converted(source, tmp_path, **args)
    loaded = load_model(out)
    assert loaded.model.end2end is True
    x, _ = preprocess([frame], 128)
    _, one2one = branch_outputs(source, x)
    with torch.no_grad():
        torch.testing.assert_close(loaded.model(x), one2one, atol=1e-5, rtol=1e-5)
    det = Detector(out, conf=0.25, iou=IOU, max_det=MAX_DET)  # fewer than max_det: no cut among equal scores
    want = postprocess(one2one, conf=0.25, iou=IOU, max_det=MAX_DET, end2end=True)[0]
    assert det.end2end is True and len(want) > 0
    assert_same(det.postprocess(det.backend.run(x.numpy()), 1)[0], want)


@pytest.mark.parametrize("imgsz, kept", [([128, 96], 128), (100, None), ("640", None)])
def test_convert_keeps_train_args_imgsz(source, tmp_path, capsys, imgsz, kept):
    out = converted(source, tmp_path, imgsz=imgsz)
    assert (f"tensors, trained at {kept} -> " in capsys.readouterr().out) == (kept is not None)
    assert load_model(out).imgsz == kept
    backend = open_backend(out)
    assert list(backend.meta["imgsz"]) == [kept or 640] * 2  # predict's size: the trained one, else 640


def test_gnv2_yolov10_keeps_one_to_one(tmp_path):
    """gnv2's own YOLOv10 weights say nothing about end2end and decode as before; a bad flag is one error line."""
    path = save_weights(build_model("yolov10n", names=NAMES), tmp_path / "own.pt")
    assert "end2end" not in json.loads(read_checkpoint(path)["model_cfg"])
    assert load_model(path).model.end2end is True
    ckpt = torch.load(path, weights_only=True)
    for bad, words in ((dict(ckpt, model_cfg=json.dumps(dict(json.loads(ckpt["model_cfg"]), end2end="no"))),
                        "end2end"),):
        torch.save(bad, tmp_path / "bad.pt")
        with pytest.raises(CheckpointError, match=words):
            load_model(tmp_path / "bad.pt")
    v8 = torch.load(save_weights(build_model("yolov8n", names=NAMES), tmp_path / "v8.pt"), weights_only=True)
    torch.save(dict(v8, model_cfg=json.dumps(dict(json.loads(v8["model_cfg"]), end2end=False))), tmp_path / "v8b.pt")
    with pytest.raises(CheckpointError, match="YOLOv10"):
        load_model(tmp_path / "v8b.pt")
