"""``batch_norm_rows``: BatchNorm over feature rows that may be none (a batch without points) or
one (all points in one voxel)."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from cod_detectors.ops.batch_norm import batch_norm_rows


def _rows(n: int, seed: int) -> torch.Tensor:
    return torch.randn(n, 3, generator=torch.Generator().manual_seed(seed)) * 2 + 1


def test_an_empty_batch_does_not_weigh_in_the_cumulative_average() -> None:
    """Precise BatchNorm statistics (``momentum=None``) are the plain average over batches; an
    empty batch between two others leaves the average of the two."""
    reference, norm = nn.BatchNorm1d(3, momentum=None), nn.BatchNorm1d(3, momentum=None)
    a, b = _rows(6, 0), _rows(9, 1)
    for rows in (a, b):
        reference(rows)
    for rows in (a, a[:0], b):
        out = batch_norm_rows(norm, rows)
        assert out.shape == rows.shape
    assert int(norm.num_batches_tracked) == 2
    torch.testing.assert_close(norm.running_mean, reference.running_mean, rtol=0, atol=0)
    torch.testing.assert_close(norm.running_var, reference.running_var, rtol=0, atol=0)
    # the plain call, for contrast: torch counts the empty batch and the average drifts
    drifted = nn.BatchNorm1d(3, momentum=None)
    for rows in (a, a[:0], b):
        drifted(rows)
    assert not torch.equal(drifted.running_mean, reference.running_mean)


def test_an_empty_batch_stays_in_the_graph_with_zero_gradients() -> None:
    norm = nn.BatchNorm1d(3)
    rows = torch.zeros(0, 3, requires_grad=True)
    out = batch_norm_rows(norm, rows)
    assert out.shape == (0, 3) and out.grad_fn is not None
    out.sum().backward()
    assert torch.equal(norm.weight.grad, torch.zeros(3))
    assert torch.equal(norm.bias.grad, torch.zeros(3))


def test_one_row_is_normalized_with_the_running_statistics_and_not_counted() -> None:
    """torch refuses one row in training mode (no batch variance); ``batch_norm_rows``
    normalizes it as eval mode does, keeps the statistics and the count, and trains the affine
    parameters and what is below."""
    norm = nn.BatchNorm1d(3, momentum=None)
    norm(_rows(7, 3))
    with torch.no_grad():
        norm.weight.uniform_(0.5, 1.5)
        norm.bias.uniform_(-0.5, 0.5)
    with pytest.raises(ValueError, match="more than 1 value"):
        nn.BatchNorm1d(3)(_rows(1, 4))
    mean, var = norm.running_mean.clone(), norm.running_var.clone()
    row = _rows(1, 4).requires_grad_(True)
    out = batch_norm_rows(norm, row)
    assert norm.training and int(norm.num_batches_tracked) == 1
    assert torch.equal(norm.running_mean, mean) and torch.equal(norm.running_var, var)
    expected = (row - mean) / torch.sqrt(var + norm.eps) * norm.weight + norm.bias
    torch.testing.assert_close(out, expected)
    out.sum().backward()
    assert row.grad is not None and norm.weight.grad is not None and norm.bias.grad is not None
    assert row.grad.abs().sum() > 0


def test_non_empty_rows_eval_mode_and_sync_batch_norm_are_plain_calls() -> None:
    rows = _rows(2, 2)
    a, b = nn.BatchNorm1d(3), nn.BatchNorm1d(3)
    torch.testing.assert_close(batch_norm_rows(a, rows), b(rows), rtol=0, atol=0)
    assert int(a.num_batches_tracked) == int(b.num_batches_tracked) == 1
    a.eval()
    assert batch_norm_rows(a, rows[:0]).shape == (0, 3)
    # SyncBatchNorm's statistics are the global batch's, updated on every rank alike: its count
    # moves with the other ranks' (here: one process, no process group)
    sync = nn.SyncBatchNorm(3)
    batch_norm_rows(sync, rows[:0])
    assert int(sync.num_batches_tracked) == 1
