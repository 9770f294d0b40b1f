"""Speed benchmark: the fixture tiled to KITTI-val size, full protocol plus CP, timed.

"Full protocol" = bbox, BEV, 3D and AOS × Car, Pedestrian, Cyclist × easy/moderate/hard,
R11 and R40 (both always computed), then Consistency Precision at the default thresholds.
Two figures: in memory (frames already parsed) and from files (reading the tiled label
and result folders from a temporary directory, page cache warm).
"""

from __future__ import annotations

import dataclasses
import os
import resource
import shutil
import statistics
import tempfile
import time
import tracemalloc
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from cod_eval.consistency import evaluate_cp_frames
from cod_eval.kitti_dirs import load_kitti_dirs
from cod_eval.kitti_objects import KittiObjects
from cod_eval.kitti_protocol import evaluate_kitti_frames

__all__ = ["KITTI_VAL_FRAMES", "run_benchmark", "tile_frames", "write_tiled_dirs"]

KITTI_VAL_FRAMES = 3769


def tile_frames(
    gt: Sequence[KittiObjects], dt: Sequence[KittiObjects], n_frames: int
) -> tuple[list[KittiObjects], list[KittiObjects]]:
    """Repeat the frames cyclically to ``n_frames``, renumbered ``000000``, ``000001``, …"""
    out_gt, out_dt = [], []
    for i in range(n_frames):
        fid = f"{i:06d}"
        out_gt.append(dataclasses.replace(gt[i % len(gt)], frame_id=fid))
        out_dt.append(dataclasses.replace(dt[i % len(dt)], frame_id=fid))
    return out_gt, out_dt


def write_tiled_dirs(
    label_dir: Path, result_dir: Path, frame_ids: Sequence[str], out: Path, n_frames: int
) -> tuple[Path, Path]:
    """Copy label/result files cyclically to ``out/label_2`` and ``out/results/data``."""
    labels, results = out / "label_2", out / "results" / "data"
    labels.mkdir(parents=True)
    results.mkdir(parents=True)
    for i in range(n_frames):
        src = frame_ids[i % len(frame_ids)]
        shutil.copyfile(label_dir / f"{src}.txt", labels / f"{i:06d}.txt")
        if (result_dir / f"{src}.txt").is_file():
            shutil.copyfile(result_dir / f"{src}.txt", results / f"{i:06d}.txt")
    return labels, out / "results"


def _full_protocol(gt: Sequence[KittiObjects], dt: Sequence[KittiObjects]) -> None:
    evaluate_kitti_frames(gt, dt, metrics=("bbox", "bev", "3d", "aos"))
    evaluate_cp_frames(gt, dt)


def _timed(fn, repeats: int) -> dict[str, float]:
    """Best and median wall seconds, and median CPU seconds of this process (the CPU
    figure is what a busy shared machine distorts least)."""
    wall, cpu = [], []
    for _ in range(repeats):
        start, start_cpu = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - start)
        cpu.append(time.process_time() - start_cpu)
    return {
        "best": min(wall),
        "median": statistics.median(wall),
        "cpu_median": statistics.median(cpu),
    }


def run_benchmark(
    fixture_dir: str | Path, *, n_frames: int = KITTI_VAL_FRAMES, repeats: int = 5
) -> dict[str, Any]:
    """Time the full protocol on the fixture (``label_2/``, ``results/data/``) tiled to
    ``n_frames``. Returns seconds (best and median of ``repeats``), peak memory and load."""
    fixture_dir = Path(fixture_dir)
    load_before = os.getloadavg()
    base = load_kitti_dirs(fixture_dir / "label_2", fixture_dir / "results")
    gt, dt = tile_frames(base.gt, base.dt, n_frames)
    _full_protocol(gt, dt)  # warm-up (imports, caches)
    memory_times = _timed(lambda: _full_protocol(gt, dt), repeats)

    with tempfile.TemporaryDirectory(prefix="cod-eval-bench-") as tmp:
        labels, results = write_tiled_dirs(
            fixture_dir / "label_2",
            fixture_dir / "results" / "data",
            base.frame_ids,
            Path(tmp),
            n_frames,
        )

        def from_files() -> None:
            loaded = load_kitti_dirs(labels, results)
            _full_protocol(loaded.gt, loaded.dt)

        file_times = _timed(from_files, repeats)
        tracemalloc.start()
        from_files()
        _, traced_peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
    max_rss_kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return {
        "frames": n_frames,
        "gt_objects": sum(len(g) for g in gt),
        "result_lines": sum(len(d) for d in dt),
        "in_memory_s": memory_times,
        "from_files_s": file_times,
        "peak_traced_mib": traced_peak / 2**20,
        "max_rss_mib": max_rss_kib / 1024,
        "cpu_count": os.cpu_count(),
        "affinity_cpus": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
        "loadavg_before": load_before,
        "loadavg_after": os.getloadavg(),
        "repeats": repeats,
    }
