"""Batch buffers in shared memory that each dataloader worker reuses once the main process lets go.

A worker hands a batch to the main process through shared memory. A fresh shared buffer per batch costs
the kernel a page allocation and a zeroing for every 4 KiB of it (a 640 px batch of 16 is 19.7 MB:
about 10 ms on a 2-core machine, a quarter of what building the batch costs once the images are in
RAM). Here each worker keeps a few buffers and fills one again only after the main process has dropped
the batch that used it.

The hand-over is one shared integer per buffer: 0 means the worker may fill it; a worker sets it to
the batch's generation (never 0, unique to the worker process) before sending, and the main process
sets it back to 0 when its tensor of that batch is garbage (``weakref.finalize``), only if it still
holds that generation. So a worker writes only over a 0 and the main process only 0 over a non-zero:
no lock is needed, and a late release cannot free a buffer that a newer batch uses. A main process
that keeps every batch (``list(loader)``) simply makes the workers fall back to fresh buffers.
"""

import os
import weakref

import numpy as np
import torch
from torch.utils.data import get_worker_info

BUFFER_KEY = "_buffer"  # the (slot, generation) a pooled batch carries from its worker to the main process


def shared_uint8(shape):
    """An empty uint8 tensor whose storage is shared memory from the start (sending it copies nothing)."""
    new_shared = getattr(torch.UntypedStorage, "_new_shared", None)
    if new_shared is None:  # a torch without it: moving the empty tensor costs one copy of it
        return torch.empty(shape, dtype=torch.uint8).share_memory_()
    return torch.empty(0, dtype=torch.uint8).set_(new_shared(int(np.prod(shape)))).view(shape)


def batch_tensor(shape):
    """An empty uint8 batch tensor: shared memory in a worker (torch would copy it there to send it), plain in
    the main process."""
    return shared_uint8(shape) if get_worker_info() is not None else torch.empty(shape, dtype=torch.uint8)


class BatchPool:
    """``slots`` reusable shared buffers per worker; made in the main process before the workers start."""

    def __init__(self, workers: int, slots: int):
        self.slots = int(slots)
        self.state = torch.zeros(max(int(workers), 1) * self.slots, dtype=torch.int64).share_memory_()
        self._buffers = {}  # worker-local (each worker fills its own copy): slot -> shared uint8 tensor
        self._generation = 0

    def acquire(self, shape):
        """(tensor, slot, generation) to fill: a reused buffer of this worker when one is free, else a fresh
        ``batch_tensor`` (slot -1); in the main process (no worker) always the latter."""
        info = get_worker_info()
        if info is None:
            return batch_tensor(shape), -1, 0
        state = self.state.numpy()
        need = int(np.prod(shape))
        for slot in range(info.id * self.slots, (info.id + 1) * self.slots):
            if state[slot] != 0:
                continue
            buffer = self._buffers.get(slot)
            if buffer is None or buffer.numel() < need:
                buffer = self._buffers[slot] = shared_uint8((need,))
            self._generation += 1
            generation = (os.getpid() << 32) + self._generation
            state[slot] = generation
            return buffer[:need].view(shape), slot, generation
        return batch_tensor(shape), -1, 0

    def release(self, slot: int, generation: int):
        """Main process: the batch of (slot, generation) is gone, its buffer may be filled again."""
        state = self.state.numpy()
        if state[slot] == generation:
            state[slot] = 0

    def watch(self, batches):
        """Yield ``batches`` (a DataLoader iterator), arranging each pooled batch's release for when its
        images tensor is garbage."""
        for batch in batches:
            slot, generation = batch.pop(BUFFER_KEY, (-1, 0))
            if slot >= 0:
                weakref.finalize(batch["images"], self.release, slot, generation)
            yield batch
