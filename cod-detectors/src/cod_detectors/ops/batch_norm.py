"""BatchNorm over per-point, per-pillar or per-site feature rows, also when there are none or
only one.

A batch whose point clouds have no point in range gives ``(0, C)`` rows. Skipping the norm
for them looks harmless on one process and is wrong under DistributedDataParallel:

- a :class:`torch.nn.SyncBatchNorm` gathers statistics from every rank in its forward and
  reduces gradients in its backward, so a rank that skips it leaves the others waiting in a
  collective (or, worse, pairs their collective with another one);
- the norm's weight and bias get no gradient on that rank, and DDP without unused-parameter
  search expects one of every parameter from every rank.

So the rows always go through the norm (torch normalizes an empty input to an empty output
that stays in the autograd graph: zero gradients). A plain BatchNorm leaves its running mean
and variance unchanged on an empty input but counts it in ``num_batches_tracked``, which sets
the weights of the cumulative average (``momentum=None``: precise BatchNorm statistics); the
count is put back, so an empty batch counts for nothing. A SyncBatchNorm keeps its count: its
statistics are the global batch's, updated on every rank alike.

One row (a batch whose points all fall into one voxel, or into one site of a deep, strided
layer) has no batch variance, and torch refuses it in training mode ("Expected more than 1
value per channel"). Such a row is normalized with the running statistics, which it does not
change (what a BatchNorm does in eval mode); a SyncBatchNorm of a distributed run normalizes
it with the global batch's, as torch allows.
"""

from __future__ import annotations

import torch
from torch import nn

__all__ = ["batch_norm_rows"]


def batch_norm_rows(norm: nn.Module, rows: torch.Tensor) -> torch.Tensor:
    """``norm(rows)`` for ``(N, C)`` rows, N ≥ 0 (see the module docstring for N ≤ 1)."""
    count = getattr(norm, "num_batches_tracked", None)
    if (
        rows.shape[0] > 1
        or count is None
        or not norm.training
        or isinstance(norm, nn.SyncBatchNorm)
    ):
        return norm(rows)
    if rows.shape[0] == 1:  # through the module, so that its hooks see the call
        norm.train(False)
        try:
            return norm(rows)
        finally:
            norm.train(True)
    before = count.clone()
    out = norm(rows)
    count.copy_(before)
    return out
