"""Generation rate of the synthetic KITTI writer on one core.

    .venv/bin/python benchmarks/synth_speed.py --frames 40 [--format kitti] [--png-level 0]

Pins numpy/OpenCV to one thread, writes the frames (files included: .bin, .png, calib, labels)
and prints frames per second of wall time and of process CPU time, plus a per-stage split of the
CPU time measured on separate frames. The machine may be shared: CPU time is the number to
compare (wall time counts other processes' turns too).
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import argparse
import json
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np


def stage_split(frames: int, seed: int, png_level: int) -> dict[str, float]:
    """Mean CPU milliseconds per stage of the KITTI pipeline."""
    from cod_datasets.synthetic.camera import render_camera
    from cod_datasets.synthetic.labels import LabelRules, make_labels
    from cod_datasets.synthetic.lidar import simulate_lidar
    from cod_datasets.synthetic.rigs import kitti_rig
    from cod_datasets.synthetic.scene import SceneOptions, build_scene
    from cod_datasets.synthetic.writer import frame_rng, png_params

    rig = kitti_rig()
    totals = dict.fromkeys(("scene", "lidar", "camera", "labels", "png"), 0.0)
    for i in range(frames):
        rng = frame_rng(seed + 1, i)
        t = [time.process_time()]
        scene = build_scene(rng, rig, SceneOptions())
        t.append(time.process_time())
        scan = simulate_lidar(scene, rig, rng)
        t.append(time.process_time())
        render = render_camera(scene, rig, rng)
        t.append(time.process_time())
        make_labels(scene, rig, render, scan, LabelRules())
        t.append(time.process_time())
        cv2.imencode(".png", render.image[..., ::-1], png_params(png_level))
        t.append(time.process_time())
        for key, dt in zip(totals, np.diff(t)):
            totals[key] += dt
    return {k: round(1000 * v / frames, 1) for k, v in totals.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=40)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--format", default="kitti", choices=["kitti", "dair-v2x-i"])
    parser.add_argument("--png-level", type=int, default=0, help="zlib level of the PNGs (0-9)")
    parser.add_argument(
        "--out", type=Path, default=None, help="where to write (default: a temp folder)"
    )
    args = parser.parse_args()
    cv2.setNumThreads(1)
    from cod_datasets.synthetic import write_synthetic_dataset

    with tempfile.TemporaryDirectory() as tmp:
        out = args.out or Path(tmp) / "synth"
        png = {"png_level": args.png_level} if args.format == "kitti" else {}
        write_synthetic_dataset(
            out_dir=Path(tmp) / "warmup", format=args.format, frames=1, seed=args.seed + 99, **png
        )
        wall, cpu = time.perf_counter(), time.process_time()
        write_synthetic_dataset(
            out_dir=out, format=args.format, frames=args.frames, seed=args.seed, **png
        )
        wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    result = {
        "format": args.format,
        "png_level": args.png_level if args.format == "kitti" else None,
        "frames": args.frames,
        "wall_s": round(wall, 2),
        "cpu_s": round(cpu, 2),
        "frames_per_s_wall": round(args.frames / wall, 2),
        "frames_per_s_cpu": round(args.frames / cpu, 2),
        "load_average": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
    }
    if args.format == "kitti":
        result["cpu_ms_per_stage"] = stage_split(min(args.frames, 10), args.seed, args.png_level)
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
