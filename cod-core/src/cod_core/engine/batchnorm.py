"""Precise BatchNorm statistics: recompute every BatchNorm's running mean and variance as the
plain average over a set of batches.

A short run cannot wait for the running averages (momentum 0.01 in the published plans) to
forget their initial values, so an evaluation right after a few hundred steps sees statistics
the trained network never produced; this pass replaces them with the trained network's own.
"""

from __future__ import annotations

from collections.abc import Iterable

import torch
from torch import nn

from cod_core.structures import Batch

__all__ = ["recalibrate_batchnorm"]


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
