"""The CPU conv kernels: Winograd computes one training step like the direct kernel (within a stated bound),
and the start-up check (conv_kernel: auto) keeps the kernel set that is faster on the machine it runs on,
printing both timings."""

import subprocess
import sys

import pytest
import torch
import yaml

from gnv2.models import build_model
from gnv2.train import kernel_choice
from gnv2.train.kernel_choice import MARGIN, apply_kernels, candidate_sets, choose_kernels, time_step
from gnv2.train.loss import build_loss
from gnv2.train.train_kernels import winograd_available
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


def test_the_check_keeps_direct_unless_another_set_is_clearly_faster(monkeypatch):
    model, images, targets, loss_fn = tiny_problem()
    before = {k: v.clone() for k, v in model.state_dict().items()}

    def scripted(seconds):
        def fake_step(m, *_):
            fast = any(type(x).__name__ == "WinogradConv2d" for x in m.modules())
            return seconds["winograd" if fast else "direct"]
        return fake_step

    for timings, expected in [({"direct": 1.0, "winograd": 0.8}, "winograd"),
                              ({"direct": 1.0, "winograd": 1.0 - MARGIN / 2}, "direct"),  # a near tie
                              ({"direct": 1.0, "winograd": 1.4}, "direct")]:
        monkeypatch.setattr(kernel_choice, "time_step", scripted(timings))
        best, timed = choose_kernels(model, images, targets, loss_fn, ["direct", "winograd"])
        assert best == expected and timed == timings
    assert all(torch.equal(v, before[k]) for k, v in model.state_dict().items())  # the check left no trace
    assert all(type(m) is torch.nn.Conv2d for m in model.modules() if isinstance(m, torch.nn.Conv2d))


def test_candidates_follow_the_setting_and_the_model():
    v8 = build_model("yolov8n", nc=2)
    ghost = build_model("gnv2", nc=2)  # GhostNetV2's DFC gate has 1xk depthwise convs
    wino = ["winograd"] if winograd_available() else []
    assert candidate_sets(v8, "auto", "cpu") == ["direct"] + wino
    assert candidate_sets(ghost, "auto", "cpu") == ["direct", "row-depthwise"] + wino
    assert candidate_sets(v8, "direct", "cpu") == ["direct"]
    assert candidate_sets(v8, "auto", "cuda") == ["direct"]
    if winograd_available():
        assert candidate_sets(v8, "winograd", "cpu") == ["winograd"]
    with pytest.raises(ConfigError, match="conv_kernel"):
        from gnv2.train import train
        train("yolov8n", "unused.yaml", conv_kernel="fft")


@needs_nnpack
def test_start_up_check_keeps_the_set_that_is_faster_here(capsys):
    """The real check on this machine, then an independent timing of both sets (more rounds, quickest step
    of each): the kept set is never clearly slower than the other. Near ties may go either way."""
    model, images, targets, loss_fn = tiny_problem(imgsz=160, batch=8)
    best, timed = choose_kernels(model, images, targets, loss_fn, ["direct", "winograd"])
    check = {}
    for name in ["direct", "winograd"] * 5:
        apply_kernels(model, name)
        check.setdefault(name, []).append(time_step(model, images, loss_fn, targets))
    independent = {n: min(ts) for n, ts in check.items()}
    other = "winograd" if best == "direct" else "direct"
    with capsys.disabled():
        print(f"\nconv kernel check (s/step): {timed} -> {best}; independent check {independent}")
    assert independent[best] <= 1.15 * independent[other]


def test_train_prints_both_timings_and_records_the_choice(tiny_data, tmp_path):
    flags = [f"--{'' if v is True else 'no-' if v is False else ''}{k.replace('_', '-')}"
             + ("" if isinstance(v, bool) else f"={v}") for k, v in dict(TINY, conv_kernel="auto").items()]
    out = subprocess.run([sys.executable, "-m", "gnv2", "train", "--model", "yolov8n", "--data", str(tiny_data),
                          "--out", str(tmp_path), "--name", "auto", *flags], capture_output=True, text=True,
                         timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    line = next(x for x in (out.stderr + out.stdout).splitlines() if x.startswith("conv kernels: "))
    chosen = yaml.safe_load((tmp_path / "auto" / "args.yaml").read_text())["conv_kernel"]
    assert line.split(" -> ")[1].split()[0] == chosen
    timed = dict(part.rsplit(" ", 2)[:2] for part in line[len("conv kernels: "):].split(" per step")[0].split(", "))
    timed = {k: float(v) for k, v in timed.items()}
    assert "direct" in timed and (len(timed) > 1) == winograd_available()
    fastest = min(timed, key=timed.get)
    assert chosen == (fastest if timed[fastest] <= (1 - MARGIN) * timed["direct"] else "direct")
