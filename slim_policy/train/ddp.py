"""Data parallelism: one process per device, launched by ``torchrun`` (env:// rendezvous).

``torchrun --nproc_per_node G [--nnodes N ...] -m slim_policy.cli train ...`` sets RANK, WORLD_SIZE and
LOCAL_RANK; without them training runs as a single process. CUDA ranks use NCCL on device LOCAL_RANK,
CPU ranks gloo. The global batch is fixed by ``--batch-size`` and split evenly, so G processes follow
the same trajectory as one process with that batch (up to float reduction order). Rank 0 alone writes
checkpoints, logs and plots; multi-node runs need the run directory on a shared filesystem for resuming.
"""
from __future__ import annotations

import os
from dataclasses import dataclass

import torch
import torch.distributed as dist


@dataclass(frozen=True)
class Dist:
    rank: int = 0
    world: int = 1
    local_rank: int = 0
    device: torch.device = torch.device("cpu")

    @property
    def main(self) -> bool:
        return self.rank == 0

    @property
    def enabled(self) -> bool:
        return self.world > 1


def init_distributed(device: str | None = None) -> Dist:
    """Join the process group described by torchrun's environment (single process when it is absent)."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank, local_rank = int(os.environ.get("RANK", "0")), int(os.environ.get("LOCAL_RANK", "0"))
    want = device or ("cuda" if torch.cuda.is_available() else "cpu")
    if want.startswith("cuda"):
        if not torch.cuda.is_available():
            raise ValueError("device 'cuda' requested but torch sees no CUDA device")
        # One device per rank under torchrun; a single process takes the one it was given (cuda = cuda:0).
        dev = torch.device("cuda", local_rank) if world > 1 else torch.device(want)
        dev = torch.device("cuda", dev.index or 0)
        torch.cuda.set_device(dev)
    elif want == "cpu":
        dev = torch.device("cpu")
    else:
        raise ValueError(f"unknown device {want!r}; use cpu or cuda")
    if world > 1 and not dist.is_initialized():
        dist.init_process_group("nccl" if dev.type == "cuda" else "gloo", rank=rank, world_size=world)
    return Dist(rank=rank, world=world, local_rank=local_rank, device=dev)


def shutdown(d: Dist) -> None:
    if d.enabled and dist.is_initialized():
        dist.destroy_process_group()


def barrier(d: Dist) -> None:
    if d.enabled:
        dist.barrier()


def mean_across(d: Dist, values: dict[str, torch.Tensor]) -> dict[str, float]:
    """Scalars averaged over ranks in ONE all-reduce (each rank's are means over equal local batches)."""
    keys = sorted(values)
    if not keys:
        return {}
    stacked = torch.stack([values[k].detach().float().reshape(()) for k in keys])
    if d.enabled:
        stacked = stacked.to(d.device)
        dist.all_reduce(stacked)
        stacked /= d.world
    return dict(zip(keys, stacked.tolist()))
