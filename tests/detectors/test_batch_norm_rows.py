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


def test_non_empty_rows_eval_mode_and_a_lone_sync_batch_norm_are_plain_calls() -> None:
    rows = _rows(2, 2)
    a, b = nn.BatchNorm1d(3), nn.BatchNorm1d(3)
    torch.testing.assert_close(batch_norm_rows(a, rows), b(rows), rtol=0, atol=0)
    assert int(a.num_batches_tracked) == int(b.num_batches_tracked) == 1
    a.eval()
    torch.testing.assert_close(batch_norm_rows(a, rows[:1]), b.eval()(rows[:1]), rtol=0, atol=0)
    # a SyncBatchNorm outside a process group is a plain BatchNorm: one row is not refused,
    # an empty batch not counted
    sync = nn.SyncBatchNorm(3)
    batch_norm_rows(sync, rows[:0])
    batch_norm_rows(sync, rows[:1])
    assert int(sync.num_batches_tracked) == 0 and sync.training


def test_training_mode_comes_back_when_the_norm_raises() -> None:
    norm = nn.BatchNorm1d(3)
    norm.register_forward_pre_hook(lambda module, inputs: 1 / 0)
    with pytest.raises(ZeroDivisionError):
        batch_norm_rows(norm, _rows(1, 0))
    assert norm.training


def test_without_running_statistics_one_row_keeps_torchs_error() -> None:
    norm = nn.BatchNorm1d(3, track_running_stats=False)
    assert batch_norm_rows(norm, _rows(1, 0)[:0]).shape == (0, 3)
    with pytest.raises(ValueError, match="more than 1 value"):
        batch_norm_rows(norm, _rows(1, 0))


_SYNCED = """
import os, sys, torch, torch.distributed as dist
from torch import nn
from cod_detectors.ops.batch_norm import batch_norm_rows
dist.init_process_group("gloo")
rank = dist.get_rank()
norm = nn.SyncBatchNorm(3)
with torch.no_grad():
    norm.running_mean.fill_(0.5); norm.running_var.fill_(2.0)
rows = {"one": torch.ones(1 - rank, 3) * 3, "none": torch.ones(0, 3),
        "two": torch.ones(1, 3) * (rank + 1)}[sys.argv[1]]
try:
    out = batch_norm_rows(norm, rows)
except ValueError as err:  # torch's SyncBatchNorm syncs CUDA tensors only
    print("synced" if "GPU" in str(err) else f"error {err}")
    sys.exit(0)
expected = (rows - 0.5) / (2.0 + norm.eps) ** 0.5
assert torch.allclose(out, expected), (out, expected)
assert int(norm.num_batches_tracked) == 0 and norm.training
assert float(norm.running_mean[0]) == 0.5 and float(norm.running_var[0]) == 2.0
print("as in eval")
"""


@pytest.mark.parametrize(("case", "path"), [("one", "as in eval"), ("none", "as in eval"),
                                             ("two", "synced")])  # fmt: skip
def test_a_sync_batch_norm_decides_on_the_global_row_count(tmp_path, case, path) -> None:
    """Two gloo processes: one global row (rank 0 has it) or none are normalized as in eval
    mode on both ranks, without a sync; two rows (one per rank) take torch's synced path
    (which refuses CPU tensors, so reaching it is the observable here)."""
    import os
    import socket
    import subprocess
    import sys

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    processes = [
        subprocess.Popen(
            [sys.executable, "-c", _SYNCED, case], text=True, stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            env={**os.environ, "OMP_NUM_THREADS": "1", "WORLD_SIZE": "2", "RANK": str(rank),
                 "MASTER_ADDR": "127.0.0.1", "MASTER_PORT": str(port)},
        )
        for rank in range(2)
    ]  # fmt: skip
    try:
        results = [process.communicate(timeout=120) for process in processes]
    finally:
        for process in processes:
            process.kill()
    for process, (out, err) in zip(processes, results):
        assert process.returncode == 0, err[-2000:]
        assert out.strip() == path, err[-2000:]
