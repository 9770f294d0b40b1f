"""What RT-DETR's training does differently under ``torch.distributed``.

Two things keep ranks in step: a loss normalizer (the number of objects) is the average over
ranks, not each rank's own count, so every rank's gradient has the same scale (DETR's
convention); and a batch without objects still runs the denoising graph (zero-weighted, see
:func:`~.denoising.build_denoising_queries`), so every rank uses every parameter.
"""

from __future__ import annotations

import torch
import torch.distributed as dist

__all__ = ["average_count", "is_distributed"]


def is_distributed() -> bool:
    """True when a default process group is initialized."""
    return dist.is_available() and dist.is_initialized()


def average_count(count: float, device: torch.device | str) -> float:
    """``count`` averaged over the ranks (itself when not distributed), at least 1."""
    if is_distributed():
        value = torch.tensor([float(count)], dtype=torch.float64, device=device)
        dist.all_reduce(value)
        count = float(value.item()) / dist.get_world_size()
    return max(float(count), 1.0)
