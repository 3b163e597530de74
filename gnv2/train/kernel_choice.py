"""Which CPU conv kernels a run trains with: the set its config names, never one picked by timing.

oneDNN's direct kernels are the default (``conv_kernel: direct``). The two training-only sets of
``gnv2.train.train_kernels`` are used only when a run asks for them: ``row-depthwise`` (1xk depthwise
weight gradients through the transposed problem) and ``winograd`` (that, plus 3x3 stride-1 convs through
NNPACK). Their gain was a few percent on one CPU and a 6x loss on another under load, and an earlier
start-up check that timed a few steps of each and kept the fastest made two runs of one command take
different kernels (so different bits) whenever the machine was busy. The set is therefore a pure
function of the config and the device: the same command trains with the same kernels on every start,
and a resumed run applies exactly the set its checkpoint records.
"""

from gnv2.train.global_pool import use_channels_last_pool_grads
from gnv2.train.row_view import use_row_view
from gnv2.train.train_kernels import use_direct_kernels, use_train_kernels, winograd_available
from gnv2.train.wide_batchnorm import use_wide_batchnorm
from gnv2.utils.errors import ConfigError

KERNEL_SETS = {  # name -> keywords of use_train_kernels
    "direct": {"winograd": False, "row_depthwise": False},
    "row-depthwise": {"winograd": False, "row_depthwise": True},
    "winograd": {"winograd": True, "row_depthwise": True},
}


def kernel_set(conv_kernel: str, device_type: str) -> str:
    """The kernel set a run on ``device_type`` trains with: the one named, on the CPU; ``direct`` elsewhere
    (the fast sets are CPU kernels). A set this torch build cannot run is a ConfigError, not a fallback."""
    name = str(conv_kernel).lower()
    if name not in KERNEL_SETS:
        raise ConfigError(f"conv_kernel: {conv_kernel!r} is not supported; use {', '.join(KERNEL_SETS)}")
    if device_type != "cpu":
        return "direct"
    if name == "winograd" and not winograd_available():
        raise ConfigError("conv_kernel: winograd needs NNPACK, which this torch build lacks; use direct")
    return name


def apply_kernels(model, name: str) -> dict:
    """Switch ``model`` to kernel set ``name``; {kernel: number of convs switched}."""
    use_direct_kernels(model)
    return use_train_kernels(model, **KERNEL_SETS[name])


def use_layout_views(model, wide_batchnorm: bool = True, row_view: bool = True) -> tuple:
    """The reformulations every training run takes after its kernel set, each a pure function of a map's layout
    (``gnv2.train.wide_batchnorm``, ``gnv2.train.row_view``, and the global pools' channels-last gradients of
    ``gnv2.train.global_pool``, which change no value); (BatchNorms, row convs) switched. The flags exist for the
    benchmarks that time the step without one of them."""
    use_channels_last_pool_grads(model)
    return (use_wide_batchnorm(model) if wide_batchnorm else 0), (use_row_view(model) if row_view else 0)


def describe(name: str, counts: dict) -> str:
    """One line for the log: the set in use and how many convs it switched."""
    used = ", ".join(f"{n} {c}" for n, c in counts.items() if c) or "none switched"
    return f"conv kernels: {name} (convs: {used})"
