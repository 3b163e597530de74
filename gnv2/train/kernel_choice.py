"""Which CPU conv kernels a run trains with, decided on the machine it runs on, as cudnn.benchmark does.

Winograd (NNPACK) 3x3 convolutions need fewer multiplies than oneDNN's direct ones, but whether that
makes a training step faster depends on the CPU: on an AVX2-only part NNPACK's kernels win, on an
AVX-512 part oneDNN's wider direct kernels do (measured: 1.80 s against 1.30 s a step). A default tuned
on one machine slows the other, so ``conv_kernel: auto`` times a few real training steps (forward, loss,
backward; no optimizer step) of each candidate on the run's own model and first batch, interleaved,
prints the timings and keeps the fastest. A set's time is its quickest timed step: other work on the
machine only ever adds time, so the minimum is the steadiest estimate of what the kernels cost. The model's weights and buffers are restored afterwards, so
the check leaves no trace in the run but the choice, which args.yaml and the checkpoints record (a
resumed run keeps it; ``--conv-kernel NAME`` repeats it). The direct kernels, which round as every other
tool does, are kept unless another set is at least ``MARGIN`` faster, so a near tie does not make two
runs of one command take different kernels.
"""

import time

import torch

from gnv2.train.train_kernels import (row_depthwise_eligible, use_direct_kernels, use_train_kernels,
                                      winograd_available, winograd_eligible)
from gnv2.utils.errors import ConfigError

MARGIN = 0.03  # a kernel set other than direct must be this much faster per step to be kept

KERNEL_SETS = {  # name -> keywords of use_train_kernels
    "direct": {"winograd": False, "row_depthwise": False},
    "row-depthwise": {"winograd": False, "row_depthwise": True},
    "winograd": {"winograd": True, "row_depthwise": True},
}


def candidate_sets(model, conv_kernel: str, device_type: str) -> list:
    """The kernel sets worth timing for ``model`` (one name means there is nothing to choose)."""
    choice = str(conv_kernel).lower()
    if device_type != "cpu" or choice == "direct":
        return ["direct"]
    if choice == "winograd":
        if not winograd_available():
            raise ConfigError("conv_kernel: winograd needs NNPACK, which this torch build lacks; use direct or auto")
        return ["winograd"]
    convs = [m for m in model.modules() if type(m) is torch.nn.Conv2d]
    names = ["direct"]
    if any(row_depthwise_eligible(m) for m in convs):
        names.append("row-depthwise")
    if winograd_available() and any(winograd_eligible(m) for m in convs):
        names.append("winograd")
    return names


def time_step(model, images, loss_fn, targets) -> float:
    """Seconds of one forward + loss + backward; gradients are dropped."""
    t = time.perf_counter()
    loss, _ = loss_fn(model(images), targets)
    loss.backward()
    seconds = time.perf_counter() - t
    model.zero_grad(set_to_none=True)
    return seconds


def choose_kernels(model, images, targets, loss_fn, names, rounds: int = 2, warmup: int = 1):
    """(chosen name, {name: s/step}); each candidate gets ``warmup`` untimed steps, then ``rounds`` timed
    ones taken in turn with the others so that machine noise hits all alike; a set's time is its minimum."""
    snapshot = {k: v.detach().clone() for k, v in model.state_dict().items()}
    timings = {name: [] for name in names}
    try:
        for r in range(warmup + rounds):
            for name in names:
                use_direct_kernels(model)
                use_train_kernels(model, **KERNEL_SETS[name])
                seconds = time_step(model, images, loss_fn, targets)
                if r >= warmup:
                    timings[name].append(seconds)
    finally:
        model.load_state_dict(snapshot)
        use_direct_kernels(model)
    seconds = {name: min(ts) for name, ts in timings.items()}
    best = min(seconds, key=seconds.get)
    if "direct" in seconds and seconds[best] > (1 - MARGIN) * seconds["direct"]:
        best = "direct"
    return best, seconds


def apply_kernels(model, name: str) -> dict:
    """Switch ``model`` to kernel set ``name``; {kernel: number of convs switched}."""
    use_direct_kernels(model)
    return use_train_kernels(model, **KERNEL_SETS[name])


def describe(name: str, seconds: dict, counts: dict) -> str:
    """One line for the log: the timings side by side and what was kept."""
    timed = ", ".join(f"{n} {s:.3f} s" for n, s in seconds.items())
    used = ", ".join(f"{n} {c}" for n, c in counts.items() if c) or "none switched"
    return f"conv kernels: {timed} per step -> {name} (convs: {used})" if seconds else \
        f"conv kernels: {name} (convs: {used})"
