"""BatchNorm over per-point, per-pillar or per-site feature rows, also when there are none or
only one.

A batch whose point clouds have no point in range gives ``(0, C)`` rows. Skipping the norm
for them looks harmless on one process and is wrong under DistributedDataParallel:

- a :class:`torch.nn.SyncBatchNorm` gathers statistics from every rank in its forward and
  reduces gradients in its backward, so a rank that skips it leaves the others waiting in a
  collective (or, worse, pairs their collective with another one);
- the norm's weight and bias get no gradient on that rank, and DDP without unused-parameter
  search expects one of every parameter from every rank.

So the rows always go through the norm, and an empty output stays in the autograd graph (zero
gradients). Called in training mode, a plain BatchNorm would leave its running mean and
variance alone on an empty input but count it in ``num_batches_tracked``, which sets the
weights of the cumulative average (``momentum=None``: precise BatchNorm statistics).

One row (a batch whose points all fall into one voxel, or into one site of a deep, strided
layer) has no batch variance, and torch refuses it in training mode ("Expected more than 1
value per channel").

So rows that cannot give batch statistics, none or one, are normalized as in eval mode: with
the running statistics, which they leave unchanged, and without counting them. The module is
called with ``training`` switched off for that call (its hooks see that). A norm without
running statistics (``track_running_stats=False``) is called as it is: an empty input works,
one row keeps torch's error. A SyncBatchNorm that syncs (training, in a process group of more
than one process) decides on the global row count, which costs one small all-reduce per call:
with more than one row in all, the call syncs on every rank; with none or one, every rank
normalizes as in eval mode, without a collective. (torch would accept one global row and
divide by ``n - 1 = 0`` in its running variance, and would move the running statistics
toward zero on an all-empty batch.)
"""

from __future__ import annotations

import torch
import torch.distributed as dist
from torch import nn

__all__ = ["batch_norm_rows"]


def _sync_group(norm: nn.Module) -> object | None:
    """The process group a SyncBatchNorm syncs over now; None when it does not sync."""
    if not isinstance(norm, nn.SyncBatchNorm) or not norm.training:
        return None
    if not (dist.is_available() and dist.is_initialized()):
        return None
    group = norm.process_group or dist.group.WORLD
    return group if dist.get_world_size(group) > 1 else None


def _as_in_eval(norm: nn.Module, rows: torch.Tensor) -> torch.Tensor:
    norm.train(False)
    try:
        return norm(rows)
    finally:
        norm.train(True)


def batch_norm_rows(norm: nn.Module, rows: torch.Tensor) -> torch.Tensor:
    """``norm(rows)`` for ``(N, C)`` rows, N ≥ 0 (see the module docstring for N ≤ 1)."""
    if not norm.training or getattr(norm, "num_batches_tracked", None) is None:
        return norm(rows)
    group = _sync_group(norm)
    if group is not None:
        total = torch.tensor([rows.shape[0]], dtype=torch.int64, device=rows.device)
        dist.all_reduce(total, group=group)
        return norm(rows) if int(total) > 1 else _as_in_eval(norm, rows)
    return norm(rows) if rows.shape[0] > 1 else _as_in_eval(norm, rows)
