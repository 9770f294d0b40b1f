"""``cod bench detectors``: CPU latency of every registered detector and preset on a KITTI-size cloud.

The cloud is KITTI training frame 000000 (about 120,000 points) when the shared sample data is
found (``$COD_SHARED_DIR`` or a ``shared/`` folder beside the working directory or one of its
parents), else a seeded synthetic cloud of 120,000 points over KITTI's field of view. Each row
also times voxelization of that cloud at the preset's voxel size. Timings are medians of
``repeats`` runs after one warm-up, in eval mode without gradients (``--quick``: the ``tiny``
presets only, 3 runs; otherwise every preset, 5 runs).
"""

from __future__ import annotations

import os
import statistics
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import torch

from cod_core.plugins.manager import list_detectors
from cod_core.plugins.specs import DetectorSpec
from cod_core.structures import Batch
from cod_core.structures.batch import collate
from cod_core.structures.frame import Frame
from cod_core.toy_data import kitti_like_calibration
from cod_detectors.ops.voxelize import batch_hard_voxelize, dynamic_voxelize

__all__ = ["benchmark_cloud", "benchmark_plan", "run_benchmark"]

#: timed runs per figure (after one warm-up): ``--quick`` and the full benchmark
QUICK_REPEATS, FULL_REPEATS = 3, 5

_KITTI_FRAME = Path("data/kitti_samples/training/velodyne/000000.bin")


def _find_kitti_frame() -> Path | None:
    roots = [Path(os.environ["COD_SHARED_DIR"])] if os.environ.get("COD_SHARED_DIR") else []
    here = Path.cwd().resolve()
    roots += [p / "shared" for p in (here, *here.parents)]
    for root in roots:
        if (root / _KITTI_FRAME).is_file():
            return root / _KITTI_FRAME
    return None


def benchmark_cloud(num_points: int = 120_000, seed: int = 0) -> tuple[np.ndarray, str]:
    """The benchmark cloud (N, 4) float32 and a description of where it came from."""
    path = _find_kitti_frame()
    if path is not None:
        points = np.fromfile(path, dtype=np.float32).reshape(-1, 4)
        return points, f"KITTI {path.name} ({len(points)} points)"
    rng = np.random.default_rng(seed)
    r = rng.uniform(2.0, 70.0, num_points) ** 1.0
    az = rng.uniform(-np.pi, np.pi, num_points)
    z = rng.uniform(-2.0, 1.0, num_points)
    points = np.stack(
        [r * np.cos(az), r * np.sin(az), z, rng.uniform(0, 1, num_points)], axis=1
    ).astype(np.float32)
    return points, f"synthetic ({num_points} points)"


def _batch(points: np.ndarray) -> Batch:
    frame = Frame(frame_id="bench", points=points, image=None, calib=kitti_like_calibration())
    return collate([frame], None)


def _median_ms(fn: Callable[[], object], repeats: int) -> float:
    """Median wall milliseconds of ``repeats`` calls of ``fn`` after one warm-up call."""
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append((time.perf_counter() - start) * 1000.0)
    return statistics.median(times)


def benchmark_plan(
    *,
    quick: bool = False,
    presets: Sequence[str] | None = None,
    detectors: Sequence[str] | None = None,
) -> list[tuple[DetectorSpec, str]]:
    """The ``(detector, preset)`` pairs a run times, in listing order.

    ``presets`` limits the presets (default: ``("tiny",)`` when ``quick``, else all);
    ``detectors`` limits the detectors by name (default: every registered one).
    """
    if presets is None and quick:
        presets = ("tiny",)
    return [
        (spec, preset)
        for spec in list_detectors()
        if detectors is None or spec.name in detectors
        for preset in spec.presets
        if presets is None or preset in presets
    ]


def _time_row(spec: DetectorSpec, preset: str, batch: Batch, source: str, repeats: int) -> dict:
    """One row: median voxelization and forward milliseconds of ``spec``'s ``preset``."""
    tensor = batch.points[0]
    row: dict = {"detector": spec.name, "preset": preset, "cloud": source, "runs": repeats}
    try:
        torch.manual_seed(0)
        model = spec.create(preset)
        model.eval()
        cfg = dict(spec.presets[preset])
        voxel_size, pc_range = cfg.get("voxel_size"), cfg.get("point_cloud_range")
        if voxel_size is not None and pc_range is not None:
            if "max_points_per_voxel" in cfg:
                mp, mv = int(cfg["max_points_per_voxel"]), int(cfg["max_voxels_test"])
                row["voxelize_ms"] = _median_ms(
                    lambda: batch_hard_voxelize([tensor], voxel_size, pc_range, mp, mv), repeats
                )
            else:
                row["voxelize_ms"] = _median_ms(
                    lambda: dynamic_voxelize(tensor, voxel_size, pc_range), repeats
                )
        with torch.no_grad():
            row["forward_ms"] = _median_ms(lambda: model(batch), repeats)
        row["parameters"] = sum(p.numel() for p in model.parameters())
    except Exception as err:  # a failing detector is reported, not fatal
        row["error"] = f"{type(err).__name__}: {err}"
    return row


def run_benchmark(
    *,
    quick: bool = False,
    presets: Sequence[str] | None = None,
    detectors: Sequence[str] | None = None,
    repeats: int | None = None,
    progress: Callable[[int, int, str], None] | None = None,
) -> list[dict]:
    """One row per ``(detector, preset)`` of :func:`benchmark_plan`: median forward latency and
    voxelization time (ms) over ``repeats`` runs (default 3 when ``quick``, else 5).

    ``progress(done, total, label)`` is called before each row and once at the end.
    """
    repeats = repeats or (QUICK_REPEATS if quick else FULL_REPEATS)
    plan = benchmark_plan(quick=quick, presets=presets, detectors=detectors)
    points, source = benchmark_cloud()
    batch = _batch(points)
    rows = []
    for done, (spec, preset) in enumerate(plan):
        if progress is not None:
            progress(done, len(plan), f"{spec.name} {preset}")
        rows.append(_time_row(spec, preset, batch, source, repeats))
    if progress is not None:
        progress(len(plan), len(plan), "done")
    keys = [
        "detector",
        "preset",
        "cloud",
        "voxelize_ms",
        "forward_ms",
        "runs",
        "parameters",
        "error",
    ]
    return [{k: row.get(k, "") for k in keys} for row in rows]
