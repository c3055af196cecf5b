"""Where a training run executes: the torchrun process group, the device, moving batches to
it, bfloat16 autocast. Single-process runs never touch `torch.distributed`.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import torch
import torch.distributed as dist


@dataclass(frozen=True)
class Distributed:
    """This process's place in the run: (0, 1, 0) without torchrun."""

    rank: int
    world_size: int
    local_rank: int

    @property
    def is_main(self) -> bool:
        return self.rank == 0


def init_distributed(device: str) -> Distributed:
    """Join the torchrun process group when WORLD_SIZE > 1 (gloo on CPU, nccl on CUDA)."""
    world_size = int(os.environ.get("WORLD_SIZE", "1"))
    if world_size <= 1:
        return Distributed(0, 1, 0)
    if not dist.is_initialized():
        dist.init_process_group(backend="nccl" if device == "cuda" else "gloo")
    return Distributed(dist.get_rank(), world_size, int(os.environ.get("LOCAL_RANK", "0")))


def run_device(device: str, context: Distributed) -> torch.device:
    if device == "cuda":
        if not torch.cuda.is_available():
            raise ValueError("--device cuda: no CUDA device is available")
        torch.cuda.set_device(context.local_rank)
        return torch.device("cuda", context.local_rank)
    if device != "cpu":
        raise ValueError(f"device must be cpu or cuda, got {device!r}")
    return torch.device("cpu")


def batch_to_device(batch: Mapping[str, Any], device: torch.device) -> dict[str, Any]:
    """Tensors of a collated batch on `device`; the uint8 mask becomes float32 there (it is
    copied as uint8, a quarter of the bytes)."""
    moved = {
        key: value.to(device, non_blocking=True) if isinstance(value, torch.Tensor) else value
        for key, value in batch.items()
    }
    if "mask" in moved:
        moved["mask"] = moved["mask"].float()
    return moved


def autocast(amp: bool, device: torch.device) -> torch.autocast:
    return torch.autocast(
        device_type=device.type, dtype=torch.bfloat16, enabled=amp and device.type == "cuda"
    )


def barrier(context: Distributed) -> None:
    if context.world_size > 1:
        dist.barrier()
