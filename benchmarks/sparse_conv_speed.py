"""SECOND's 3D sparse backbone (OpenPCDet VoxelBackBone8x): torch backend vs spconv CPU forward.

Input: a real KITTI frame (``shared/data/kitti_samples/training/velodyne/000000.bin``, random
points when absent) voxelized with SECOND's settings (range [0, -40, -3, 70.4, 40, 1],
voxel 0.05 x 0.05 x 0.1, 5 points, 40,000 voxels), mean VFE, grid [41, 1600, 1408].
Both implementations get the same weights and the same input in one run; the table gives
median forward times and their ratio. Run: ``.venv/bin/python benchmarks/sparse_conv_speed.py``.

Note: spconv 2.3.8's CPU scatter-add is not thread-safe (its results vary between calls with
more than one thread), so the agreement check runs spconv on one thread; its timing uses the
same thread count as ours.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path
from types import ModuleType

import numpy as np
import torch
from torch import nn

import cod_detectors.ops.sparse as cs
from cod_detectors.ops.voxelize import grid_size, hard_voxelize

FRAME = (
    Path(__file__).resolve().parents[2] / "shared/data/kitti_samples/training/velodyne/000000.bin"
)
VOXEL_SIZE = [0.05, 0.05, 0.1]
PC_RANGE = [0.0, -40.0, -3.0, 70.4, 40.0, 1.0]


def load_points() -> tuple[torch.Tensor, str]:
    if FRAME.is_file():
        pts = np.fromfile(FRAME, dtype=np.float32).reshape(-1, 4)
        return torch.from_numpy(pts), f"KITTI {FRAME.name}"
    gen = torch.Generator().manual_seed(0)
    low, high = torch.tensor([0.0, -40.0, -3.0, 0.0]), torch.tensor([70.4, 40.0, 1.0, 1.0])
    return low + (high - low) * torch.rand(120_000, 4, generator=gen), "random 120,000 points"


def backbone(lib: ModuleType, in_channels: int = 4) -> nn.Module:
    """VoxelBackBone8x from OpenPCDet's SECOND config, built from ``lib`` (ours or spconv)."""

    def block(cin: int, cout: int, kernel, key: str, *, stride=1, padding=0, conv="subm"):
        cls = lib.SubMConv3d if conv == "subm" else lib.SparseConv3d
        return lib.SparseSequential(
            cls(cin, cout, kernel, stride=stride, padding=padding, bias=False, indice_key=key),
            nn.BatchNorm1d(cout, eps=1e-3, momentum=0.01),
            nn.ReLU(),
        )

    return lib.SparseSequential(
        block(in_channels, 16, 3, "subm1", padding=1),
        block(16, 16, 3, "subm1", padding=1),
        block(16, 32, 3, "spconv2", stride=2, padding=1, conv="regular"),
        block(32, 32, 3, "subm2", padding=1),
        block(32, 32, 3, "subm2", padding=1),
        block(32, 64, 3, "spconv3", stride=2, padding=1, conv="regular"),
        block(64, 64, 3, "subm3", padding=1),
        block(64, 64, 3, "subm3", padding=1),
        block(64, 64, 3, "spconv4", stride=2, padding=(0, 1, 1), conv="regular"),
        block(64, 64, 3, "subm4", padding=1),
        block(64, 64, 3, "subm4", padding=1),
        block(64, 128, (3, 1, 1), "spconv_down2", stride=(2, 1, 1), conv="regular"),
    )


def _interleaved_ms(fns: list, repeats: int) -> list[tuple[float, float]]:
    """(median, minimum) wall time in ms of each function, timed in alternation so that
    load from other processes hits all of them alike; the minimum is the least disturbed."""
    for fn in fns:
        fn()  # warm-up
    times: list[list[float]] = [[] for _ in fns]
    for _ in range(repeats):
        for fn, out in zip(fns, times):
            start = time.perf_counter()
            fn()
            out.append((time.perf_counter() - start) * 1e3)
    return [(statistics.median(t), min(t)) for t in times]


def _canonical(indices: torch.Tensor, features: torch.Tensor):
    key = torch.zeros(indices.shape[0], dtype=torch.int64)
    for col in range(indices.shape[1]):
        key = key * 4096 + indices[:, col].long()
    order = torch.argsort(key)
    return indices[order], features[order]


def main(argv: list[str] | None = None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)
    import spconv.pytorch as spconv

    torch.manual_seed(0)
    points, source = load_points()
    voxels, coords, num = hard_voxelize(points, VOXEL_SIZE, PC_RANGE, 5, 40_000)
    features = voxels[:, :, :4].sum(1) / num.clamp(min=1)[:, None].float()  # mean VFE
    indices = torch.cat([torch.zeros_like(coords[:, :1]), coords], dim=1)
    gx, gy, gz = grid_size(VOXEL_SIZE, PC_RANGE)
    shape = [gz + 1, gy, gx]  # OpenPCDet pads z by one: [41, 1600, 1408]

    ours, theirs = backbone(cs), backbone(spconv)
    with torch.no_grad():
        for m in ours.modules():
            if isinstance(m, nn.BatchNorm1d):
                m.running_mean.uniform_(-0.1, 0.1)
                m.running_var.uniform_(0.5, 1.5)
    theirs.load_state_dict(ours.state_dict())
    ours.eval()
    theirs.eval()
    for m in ours.modules():
        if isinstance(m, cs.SubMConv3d | cs.SparseConv3d):
            m.backend = "torch"

    def run_ours():
        return ours(cs.SparseConvTensor(features, indices, shape, 1))

    def run_theirs():
        return theirs(spconv.SparseConvTensor(features, indices, shape, 1))

    with torch.no_grad():
        torch.set_num_threads(1)
        y_ours, y_theirs = run_ours(), run_theirs()
        io, fo = _canonical(y_ours.indices, y_ours.features)
        it, ft = _canonical(y_theirs.indices, y_theirs.features)
        same_sites = io.shape == it.shape and bool(torch.equal(io, it))
        max_diff = (fo - ft).abs().max().item() if same_sites else float("nan")
        torch.set_num_threads(args.threads)
        (t_ours, min_ours), (t_theirs, min_theirs) = _interleaved_ms(
            [run_ours, run_theirs], args.repeats
        )

    def train_step_ours():
        ours.zero_grad(set_to_none=True)
        run_ours().features.sum().backward()

    ours.train()  # spconv's CPU build has no backward: torch backend only
    ((t_train, min_train),) = _interleaved_ms([train_step_ours], max(2, args.repeats // 2))
    ours.eval()
    rows = [
        {
            "input": source,
            "voxels": int(indices.shape[0]),
            "out_sites": int(y_ours.indices.shape[0]),
            "threads": args.threads,
            "torch_ms": t_ours,
            "spconv_ms": t_theirs,
            "torch_min_ms": min_ours,
            "spconv_min_ms": min_theirs,
            "ratio": t_ours / t_theirs,
            "ratio_min": min_ours / min_theirs,
            "torch_train_step_ms": t_train,
            "same_sites": same_sites,
            "max_abs_diff": max_diff,
        }
    ]
    print(f"SECOND VoxelBackBone8x forward, {source}, {indices.shape[0]} voxels, grid {shape}")
    print(f"{args.threads} threads, {args.repeats} runs")
    print(f"{'backend':<10}{'median ms':>12}{'min ms':>10}")
    print(f"{'torch':<10}{t_ours:>12.1f}{min_ours:>10.1f}")
    print(f"{'spconv':<10}{t_theirs:>12.1f}{min_theirs:>10.1f}")
    print(f"ratio torch/spconv: median {t_ours / t_theirs:.2f}, min {min_ours / min_theirs:.2f}")
    print(
        f"torch backend forward + backward (train mode): median {t_train:.1f}, min {min_train:.1f}"
    )
    print(f"output sites identical: {same_sites}, max |diff| = {max_diff:.2e}")
    return rows


if __name__ == "__main__":
    main()
