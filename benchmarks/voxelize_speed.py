"""Hard and dynamic voxelization of a KITTI-size cloud with PointPillars and SECOND settings.

Input: the real frame ``shared/data/kitti_samples/training/velodyne/000000.bin`` (115,384
points) tiled/trimmed to 120,000 points, or 120,000 random points when absent. Goal: <= 10 ms
per call. spconv's ``PointToVoxel`` (CPU) is timed on the same input for reference when it
imports. Run: ``.venv/bin/python benchmarks/voxelize_speed.py``.
"""

from __future__ import annotations

import argparse
import statistics
import time
from functools import partial
from pathlib import Path

import numpy as np
import torch

from cod_detectors.ops.voxelize import dynamic_voxelize, hard_voxelize

FRAME = (
    Path(__file__).resolve().parents[2] / "shared/data/kitti_samples/training/velodyne/000000.bin"
)
SETTINGS = {
    "PointPillars": ([0.16, 0.16, 4.0], [0.0, -39.68, -3.0, 69.12, 39.68, 1.0], 32, 40_000),
    "SECOND": ([0.05, 0.05, 0.1], [0.0, -40.0, -3.0, 70.4, 40.0, 1.0], 5, 40_000),
}
NUM_POINTS = 120_000


def load_points() -> tuple[torch.Tensor, str]:
    if FRAME.is_file():
        pts = torch.from_numpy(np.fromfile(FRAME, dtype=np.float32).reshape(-1, 4))
        reps = -(-NUM_POINTS // pts.shape[0])
        return pts.repeat(reps, 1)[:NUM_POINTS].contiguous(), f"KITTI {FRAME.name} (tiled)"
    gen = torch.Generator().manual_seed(0)
    low, high = torch.tensor([-80.0, -80.0, -3.0, 0.0]), torch.tensor([80.0, 80.0, 1.0, 1.0])
    return low + (high - low) * torch.rand(NUM_POINTS, 4, generator=gen), "random points"


def _times_ms(fn, repeats: int) -> tuple[float, float]:
    """(median, minimum) wall time in ms; the minimum is the least disturbed by other load."""
    fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append((time.perf_counter() - start) * 1e3)
    return statistics.median(times), min(times)


def main(argv: list[str] | None = None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=20)
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    points, source = load_points()
    try:
        from spconv.pytorch.utils import PointToVoxel
    except Exception:
        PointToVoxel = None
    rows = []
    for name, (vsize, prange, max_points, max_voxels) in SETTINGS.items():
        voxels, _, _ = hard_voxelize(points, vsize, prange, max_points, max_voxels)
        row = {
            "setting": name,
            "points": int(points.shape[0]),
            "voxels": int(voxels.shape[0]),
            "hard_ms": _times_ms(
                partial(hard_voxelize, points, vsize, prange, max_points, max_voxels), args.repeats
            ),
            "dynamic_ms": _times_ms(partial(dynamic_voxelize, points, vsize, prange), args.repeats),
            "spconv_ms": (float("nan"), float("nan")),
        }
        if PointToVoxel is not None:
            gen = PointToVoxel(
                vsize_xyz=vsize,
                coors_range_xyz=prange,
                num_point_features=points.shape[1],
                max_num_voxels=max_voxels,
                max_num_points_per_voxel=max_points,
            )
            row["spconv_ms"] = _times_ms(partial(gen, points), args.repeats)
        rows.append(row)
    print(f"voxelization of {points.shape[0]} points ({source}), {args.threads} threads,")
    print(f"ms as median / min of {args.repeats} runs; goal <= 10 ms")
    print(f"{'setting':<14}{'voxels':>8}{'hard':>16}{'dynamic':>16}{'spconv hard':>16}")
    for r in rows:
        cells = "".join(
            f"{m:>9.2f} /{lo:>5.2f}" for m, lo in (r["hard_ms"], r["dynamic_ms"], r["spconv_ms"])
        )
        print(f"{r['setting']:<14}{r['voxels']:>8}{cells}")
    return rows


if __name__ == "__main__":
    main()
