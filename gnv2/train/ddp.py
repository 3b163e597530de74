"""Distributed data parallel as torchrun sets it up: one process per device, env:// rendezvous.

NCCL on GPUs, gloo on CPU. Only rank 0 writes files (run folder, checkpoints, plots) and validates;
the others train on their shard (the dataloader's DistributedSampler) and wait at barriers.
"""

import os
from dataclasses import dataclass

import torch
import torch.distributed as dist
import torch.nn as nn

from gnv2.utils.errors import UserError


@dataclass(frozen=True)
class DistInfo:
    rank: int = 0
    local_rank: int = 0
    world_size: int = 1

    @property
    def enabled(self) -> bool:
        return self.world_size > 1

    @property
    def is_main(self) -> bool:
        return self.rank == 0


def env_info() -> DistInfo:
    """Ranks from the torchrun environment (RANK, LOCAL_RANK, WORLD_SIZE); single process otherwise."""
    return DistInfo(
        rank=int(os.environ.get("RANK", 0)),
        local_rank=int(os.environ.get("LOCAL_RANK", 0)),
        world_size=int(os.environ.get("WORLD_SIZE", 1)),
    )


def select_device(requested, info: DistInfo) -> torch.device:
    """cuda:LOCAL_RANK under DDP on GPUs; otherwise the requested device (default cuda:0 if present)."""
    if requested in (None, "", "auto"):
        requested = "cuda" if torch.cuda.is_available() else "cpu"
    device = torch.device(requested)
    if device.type == "cuda":
        if not torch.cuda.is_available():
            raise UserError(f"device {requested!r} requested but CUDA is not available; use --device cpu")
        index = info.local_rank if info.enabled else (device.index or 0)
        torch.cuda.set_device(index)
        device = torch.device("cuda", index)
    return device


def init_distributed(info: DistInfo, device: torch.device) -> bool:
    """Join torchrun's process group; True when this call opened it (its opener closes it: a caller such as
    ``gnv2 prune`` that opened it before training keeps it across its fine-tunes; re-opening one hangs)."""
    if info.enabled and not dist.is_initialized():
        dist.init_process_group(backend="nccl" if device.type == "cuda" else "gloo")
        return True
    return False


def cleanup():
    if dist.is_available() and dist.is_initialized():
        dist.destroy_process_group()


def barrier(info: DistInfo):
    if info.enabled and dist.is_initialized():
        dist.barrier()


def broadcast_object(obj, info: DistInfo):
    """Rank 0's value on every rank (e.g. the run folder it chose)."""
    if not info.enabled:
        return obj
    box = [obj]
    dist.broadcast_object_list(box, src=0)
    return box[0]


def all_reduce_mean(t: torch.Tensor, info: DistInfo) -> torch.Tensor:
    """Mean over ranks (for logging losses)."""
    if not info.enabled:
        return t
    t = t.clone()
    dist.all_reduce(t)
    return t / info.world_size


def wrap_model(model: nn.Module, info: DistInfo, device: torch.device, sync_bn: bool) -> nn.Module:
    """SyncBN (optional) and DistributedDataParallel around the model when running distributed."""
    if not info.enabled:
        return model
    if sync_bn:
        model = nn.SyncBatchNorm.convert_sync_batchnorm(model)
    ids = [device.index] if device.type == "cuda" else None
    return nn.parallel.DistributedDataParallel(model, device_ids=ids, output_device=ids[0] if ids else None)
