"""The CPU conv kernels: the set a run trains with is the one its config names (direct by default), a pure
function of the setting and the device, never a timing; Winograd computes one training step like the direct
kernel (within a stated bound)."""

import subprocess
import sys

import pytest
import torch
import yaml

from gnv2.models import build_model
from gnv2.train import kernel_choice
from gnv2.train.config import CONV_KERNELS, resolve_config
from gnv2.train.kernel_choice import KERNEL_SETS, apply_kernels, kernel_set
from gnv2.train.loss import build_loss
from gnv2.train.train_kernels import row_depthwise_eligible, winograd_available, winograd_eligible
from gnv2.train.row_view import describe_row_view, use_row_view
from gnv2.train.wide_batchnorm import describe_wide
from gnv2.utils.defaults import load_defaults
from gnv2.utils.errors import ConfigError

from tiny_recipe import TINY

needs_nnpack = pytest.mark.skipif(not winograd_available(), reason="this torch build has no NNPACK (Winograd)")
LOSS_REL = 1e-5  # Winograd's rounding (~1e-4 per conv, as cuDNN's Winograd) on a summed loss
GRAD_REL = 5e-3  # each parameter's gradient, as a norm of the difference over the norm
TOTAL_GRAD_REL = 1e-3  # all gradients together


def tiny_problem(imgsz=64, batch=2, seed=0):
    torch.manual_seed(seed)
    model = build_model("yolov8n", nc=2).train()
    g = torch.Generator().manual_seed(seed)
    images = torch.rand(batch, 3, imgsz, imgsz, generator=g)
    targets = torch.tensor([[0, 0, 5, 5, 40, 50], [1, 1, 10, 20, 60, 60], [0, 1, 30, 2, 63, 30.0]])
    return model, images, targets, build_loss(model, load_defaults())


def one_step(model, images, targets, loss_fn, kernels):
    state = {k: v.clone() for k, v in model.state_dict().items()}  # BN statistics move on every step
    apply_kernels(model, kernels)
    model.zero_grad(set_to_none=True)
    loss, _ = loss_fn(model(images), targets)
    loss.backward()
    grads = {n: p.grad.clone() for n, p in model.named_parameters() if p.grad is not None}
    model.load_state_dict(state)
    return float(loss.detach()), grads


@needs_nnpack
def test_winograd_step_computes_the_direct_steps_loss_and_gradients_within_the_bound():
    model, images, targets, loss_fn = tiny_problem()
    direct_loss, direct = one_step(model, images, targets, loss_fn, "direct")
    wino_loss, wino = one_step(model, images, targets, loss_fn, "winograd")
    assert any(type(m).__name__ == "WinogradConv2d" for m in model.modules())
    assert wino_loss == pytest.approx(direct_loss, rel=LOSS_REL)
    assert direct.keys() == wino.keys() and len(direct) > 100
    for name in direct:
        diff = (wino[name] - direct[name]).norm() / direct[name].norm().clamp(min=1e-12)
        assert diff <= GRAD_REL, f"{name}: gradient {diff:.2e} apart"
    flat = lambda g: torch.cat([t.flatten() for t in g.values()])  # noqa: E731
    assert (flat(wino) - flat(direct)).norm() / flat(direct).norm() <= TOTAL_GRAD_REL
    again_loss, again = one_step(model, images, targets, loss_fn, "winograd")
    assert again_loss == wino_loss and all(torch.equal(again[n], wino[n]) for n in wino)  # deterministic


def test_the_set_is_the_one_named_on_the_cpu_and_direct_elsewhere():
    assert tuple(KERNEL_SETS) == CONV_KERNELS  # the config's list (torch-free) and the kernels agree
    assert load_defaults()["conv_kernel"] == "direct"
    assert kernel_set("direct", "cpu") == "direct"
    assert kernel_set("Row-Depthwise", "cpu") == "row-depthwise"
    for name in CONV_KERNELS:
        assert kernel_set(name, "cuda") == "direct"  # the fast sets are CPU kernels
    if winograd_available():
        assert kernel_set("winograd", "cpu") == "winograd"
    with pytest.raises(ConfigError, match="'fft' is not supported"):
        kernel_set("fft", "cpu")


def test_winograd_without_nnpack_is_refused_not_replaced(monkeypatch):
    monkeypatch.setattr(kernel_choice, "winograd_available", lambda: False)
    with pytest.raises(ConfigError, match="winograd needs NNPACK"):
        kernel_set("winograd", "cpu")


def test_auto_and_unknown_names_are_config_errors():
    with pytest.raises(ConfigError, match="auto .* was removed"):
        resolve_config(conv_kernel="auto")
    with pytest.raises(ConfigError, match="conv_kernel"):
        from gnv2.train import train
        train("yolov8n", "unused.yaml", conv_kernel="fft")


@pytest.mark.parametrize("model_name", ["yolov8n", "gnv2"])  # GhostNetV2's DFC gate has 1xk depthwise convs
def test_each_set_switches_exactly_its_eligible_convs(model_name):
    model = build_model(model_name, nc=2)
    convs = [m for m in model.modules() if type(m) is torch.nn.Conv2d]
    rows = sum(map(row_depthwise_eligible, convs))
    wino = sum(map(winograd_eligible, convs)) if winograd_available() else 0
    assert apply_kernels(model, "direct") == {"winograd": 0, "row_depthwise": 0}
    assert apply_kernels(model, "row-depthwise") == {"winograd": 0, "row_depthwise": rows}
    assert apply_kernels(model, "winograd") == {"winograd": wino, "row_depthwise": rows}
    assert apply_kernels(model, "direct") == {"winograd": 0, "row_depthwise": 0}
    assert all(type(m) is torch.nn.Conv2d for m in model.modules() if isinstance(m, torch.nn.Conv2d))
    assert (rows > 0) == (model_name == "gnv2") and (wino > 0) == winograd_available()


def test_train_prints_and_records_the_named_set(tiny_data, tmp_path):
    """The CLI path: the set named on the command line is the one printed and recorded, with its count."""
    name = "winograd" if winograd_available() else "row-depthwise"
    flags = [f"--{'' if v is True else 'no-' if v is False else ''}{k.replace('_', '-')}"
             + ("" if isinstance(v, bool) else f"={v}") for k, v in dict(TINY, conv_kernel=name).items()]
    out = subprocess.run([sys.executable, "-m", "gnv2", "train", "--model", "yolov8n", "--data", str(tiny_data),
                          "--out", str(tmp_path), "--name", "named", *flags], capture_output=True, text=True,
                         timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    line = next(x for x in (out.stderr + out.stdout).splitlines() if x.startswith("conv kernels: "))
    model = build_model("yolov8n", nc=2)
    counts = {k: v for k, v in apply_kernels(model, name).items() if v}
    used = ", ".join(f"{k} {v}" for k, v in counts.items()) or "none switched"
    assert line == f"conv kernels: {name} (convs: {used})"
    norms = sum(type(m) is torch.nn.BatchNorm2d for m in model.modules())  # the trainer switches them all
    assert describe_wide(norms, "cpu") in (out.stderr + out.stdout).splitlines()
    assert describe_row_view(use_row_view(model), "cpu") in (out.stderr + out.stdout).splitlines()
    assert yaml.safe_load((tmp_path / "named" / "args.yaml").read_text())["conv_kernel"] == name
