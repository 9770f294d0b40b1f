"""Precise BatchNorm statistics: recompute every BatchNorm's running mean and variance as the
plain average over a set of batches.

A short run cannot wait for the running averages (momentum 0.01 in the published plans) to
forget their initial values, so an evaluation right after a few hundred steps sees statistics
the trained network never produced; this pass replaces them with the trained network's own.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from copy import deepcopy
from typing import Any

import torch
from torch import nn

from cod_core.engine.data import FrameOrder, batches, frame_loader
from cod_core.engine.models import input_size
from cod_core.structures import Batch

__all__ = ["recalibrate_batchnorm", "with_precise_batchnorm"]


@torch.no_grad()
def recalibrate_batchnorm(
    model: nn.Module, batches: Iterable[Batch], *, device: torch.device | str = "cpu"
) -> int:
    """Reset and re-estimate the running statistics of every BatchNorm of ``model`` from
    ``batches`` (forward in training mode, targets dropped). Returns the number of batches;
    the model is left in eval mode with its momenta unchanged."""
    norms = [m for m in model.modules() if isinstance(m, nn.modules.batchnorm._BatchNorm)]
    saved = [m.momentum for m in norms]
    for m in norms:
        m.reset_running_stats()
        m.momentum = None  # cumulative average
    model.train()
    count = 0
    try:
        for batch in batches:
            batch.targets = None
            model(batch.to(device))
            count += 1
    finally:
        for m, momentum in zip(norms, saved):
            m.momentum = momentum
        model.eval()
    return count


def with_precise_batchnorm(
    model: nn.Module,
    frames: Sequence[Any],
    *,
    count: int,
    batch_size: int,
    num_workers: int,
    device: torch.device | str = "cpu",
) -> nn.Module:
    """A copy of ``model`` whose BatchNorm statistics are re-estimated on the first ``count``
    of ``frames`` in order (the same frames on every rank of a distributed run); ``model``
    itself when ``count`` ≤ 0 or it has no BatchNorm."""
    count = min(int(count), len(frames))
    if count <= 0 or not any(
        isinstance(m, nn.modules.batchnorm._BatchNorm) for m in model.modules()
    ):
        return model
    copy = deepcopy(model)
    loader = frame_loader(frames, batch_size=batch_size, input_size=input_size(model),
                          order=FrameOrder(count, shuffle=False, seed=0), num_workers=num_workers)  # fmt: skip
    recalibrate_batchnorm(copy, batches(loader), device=device)
    return copy
