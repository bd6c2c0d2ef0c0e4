"""DistributedDataParallel under ``torchrun`` (env RANK, WORLD_SIZE, LOCAL_RANK).

``torchrun --nproc_per_node=N vlink train ...`` starts N processes; each reads its rank from
the environment, joins a process group (gloo on CPU; nccl and gloo on CUDA), trains on its
shard of every batch (DistributedSampler) and only rank 0 writes files and shows the bar.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import torch
import torch.distributed as dist


@dataclass(frozen=True)
class DistInfo:
    rank: int = 0
    world_size: int = 1
    local_rank: int = 0

    @property
    def enabled(self) -> bool:
        return self.world_size > 1

    @property
    def is_main(self) -> bool:
        return self.rank == 0


def init_distributed(device_type: str) -> DistInfo:
    """Join the process group when started by torchrun; a single process otherwise."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return DistInfo()
    info = DistInfo(int(os.environ["RANK"]), world, int(os.environ.get("LOCAL_RANK", "0")))
    if not dist.is_initialized():
        # CUDA: nccl for the gradients, gloo for the small CPU tensors of the float
        # reductions below (an nccl-only group rejects CPU tensors)
        backend = "cpu:gloo,cuda:nccl" if device_type == "cuda" else "gloo"
        if device_type == "cuda":
            torch.cuda.set_device(info.local_rank)
        dist.init_process_group(backend=backend)
    return info


def all_reduce_mean(values: dict[str, float], info: DistInfo) -> dict[str, float]:
    """The mean over the ranks of each value, in one collective (every rank passes the
    same keys in the same order)."""
    if not info.enabled:
        return dict(values)
    t = torch.tensor(list(values.values()), dtype=torch.float64)
    dist.all_reduce(t)
    return {k: float(v) / info.world_size for k, v in zip(values, t.tolist(), strict=True)}


def broadcast_float(value: float, info: DistInfo, src: int = 0) -> float:
    """Rank ``src``'s ``value`` on every rank (decisions that must agree, e.g. a time plan)."""
    if not info.enabled:
        return value
    t = torch.tensor([value], dtype=torch.float64)
    dist.broadcast(t, src)
    return float(t.item())


def barrier(info: DistInfo) -> None:
    if info.enabled:
        dist.barrier()


def shutdown(info: DistInfo) -> None:
    if info.enabled and dist.is_initialized():
        dist.destroy_process_group()
