"""keep_freed_memory: after it, a large buffer that is freed stays in malloc's heap for the next step
(no fresh mmap to fault in and zero); without it glibc hands the buffer straight back to the kernel.
Each case runs in its own interpreter, as the setting is per process."""

import ctypes
import subprocess
import sys

import pytest

PROBE = r"""
import ctypes, sys
from gnv2.train import keep_freed_memory

class MallInfo2(ctypes.Structure):
    _fields_ = [(n, ctypes.c_size_t) for n in
                ("arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks", "fsmblks", "uordblks", "fordblks",
                 "keepcost")]

libc = ctypes.CDLL(None)
libc.mallinfo2.restype = MallInfo2
applied = keep_freed_memory() if sys.argv[1] == "keep" else None
import torch
x = torch.ones(64 * 2**20 // 4)  # a 64 MiB activation-sized buffer
del x
print(applied, libc.mallinfo2().fordblks)
"""


def _free_heap_bytes(mode):
    out = subprocess.run([sys.executable, "-c", PROBE, mode], check=True, capture_output=True, text=True).stdout
    applied, free = out.split()
    return applied, int(free)


@pytest.mark.skipif(not hasattr(ctypes.CDLL(None), "mallinfo2"), reason="needs glibc >= 2.33 (mallinfo2)")
def test_a_freed_large_buffer_stays_in_the_heap_only_when_asked():
    applied, kept = _free_heap_bytes("keep")
    _, default = _free_heap_bytes("default")
    assert applied == "True"
    assert kept >= 64 * 2**20  # the 64 MiB is free heap memory, ready for the next step's buffer
    assert default < 32 * 2**20  # glibc's default returned it (a fresh mmap every step)
