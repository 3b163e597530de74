"""What this CPU can do, read once from /proc/cpuinfo: precision is chosen from flags, never by timing.

Training (BF16 autocast) and deployment (OpenVINO's inference precision) both ask `has_native_bf16`, so the
two never disagree about one machine.
"""

from functools import lru_cache
from pathlib import Path

CPUINFO = Path("/proc/cpuinfo")
NATIVE_BF16_FLAGS = frozenset({"amx_bf16", "avx512_bf16"})


@lru_cache(maxsize=1)
def cpu_flags() -> frozenset:
    """The first CPU's feature flags ('flags' line of /proc/cpuinfo); empty where there is no such file."""
    try:
        text = CPUINFO.read_text()
    except OSError:
        return frozenset()
    for line in text.splitlines():
        key, _, value = line.partition(":")
        if key.strip() in ("flags", "Features"):
            return frozenset(value.split())
    return frozenset()


def has_native_bf16(flags=None) -> bool:
    """True where the CPU computes BF16 in hardware (AMX or AVX-512 BF16): emulated BF16 is slower than FP32."""
    flags = cpu_flags() if flags is None else frozenset(flags)
    return bool(flags & NATIVE_BF16_FLAGS)


def cpu_model() -> str:
    """The CPU's name ('model name' in /proc/cpuinfo, else platform.processor()): latency is only comparable on one."""
    import platform

    try:
        for line in CPUINFO.read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown CPU"


PRECISIONS = ("fp32", "bf16")


def choose_precision(requested=None, offered=("fp32",), flags=None) -> str:
    """The precision a runtime runs at on this CPU: ``requested`` when given ("fp32" forces FP32), else
    "bf16" where the runtime offers it and the CPU computes BF16 natively, else "fp32". Never by timing."""
    from gnv2.utils.errors import UserError

    if requested is not None:
        if requested not in PRECISIONS:
            raise UserError(f"--precision {requested!r}: choose one of {', '.join(PRECISIONS)}")
        if requested not in offered:
            raise UserError(f"--precision {requested}: this runtime offers {', '.join(offered)} only")
        return requested
    return "bf16" if "bf16" in offered and has_native_bf16(flags) else "fp32"


def precision_reason(precision, flags=None) -> str:
    """Why a runtime runs at ``precision`` here, for the line the CLI prints."""
    native = sorted((cpu_flags() if flags is None else frozenset(flags)) & NATIVE_BF16_FLAGS)
    if precision == "bf16":
        return f"bf16 (this CPU has {', '.join(native)})"
    return "fp32" + (" (forced)" if native else " (no native BF16 on this CPU)")
