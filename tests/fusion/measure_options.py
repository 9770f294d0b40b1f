"""Measure a fusion option on held-out synthetic frames (not a test; run as a script).

Trains ``tiny`` COD on one synthetic car-park split (seed 1) with training-time paper noise
and measures on another (seed 2, never used for training or tuning the tests): 2D Bbox AP
(Car, moderate, R40, IoU 0.7) with the true calibration and with a paper-noise draw, for each
final-score combination, plus the projection baseline of the same detector. One JSON line
per run is appended to ``--out``::

    OMP_NUM_THREADS=1 .venv/bin/python tests/fusion/measure_options.py \
        --detector pointpillars --steps 300 --set negatives=True --out /tmp/cod_measure.jsonl
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import json
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from cod_core.fusion import build_consistency_detector
from tests.fusion.overfit_support import (
    Timer,
    bbox_ap,
    moderate_cars,
    paper_noise,
    predict,
    projection_results,
    synthetic_parking_frames,
    train_cod,
    with_noise,
)

CLASSES = ("Car",)


def _frames(root: Path, frames: int, seed: int) -> list:
    if (root / "training").is_dir():
        from cod_core.plugins import get_dataset

        return list(get_dataset("kitti").build(root, "train", class_names=CLASSES))
    return synthetic_parking_frames(root, frames=frames, seed=seed)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--detector", default="pointpillars")
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--train-frames", type=int, default=24)
    parser.add_argument("--val-frames", type=int, default=12)
    parser.add_argument("--data", type=Path, default=Path("/tmp/cod_measure_data"))
    parser.add_argument("--set", action="append", default=[], help="fusion option=value")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    torch.set_num_threads(1)
    options = {}
    for item in args.set:
        key, _, value = item.partition("=")
        options[key] = ast.literal_eval(value)
    train = _frames(args.data / f"train{args.train_frames}", args.train_frames, seed=1)
    val = _frames(args.data / f"val{args.val_frames}", args.val_frames, seed=2)
    torch.manual_seed(args.seed)
    model = build_consistency_detector(detector=args.detector, class_names=CLASSES, **options)
    timer = Timer()
    history = train_cod(model, train, steps=args.steps, noise=paper_noise(100), seed=args.seed)
    noisy_val = with_noise(val, paper_noise(7))
    record = {
        "detector": args.detector,
        "steps": args.steps,
        "options": options,
        "seed": args.seed,
        "train_frames": len(train),
        "val_frames": len(val),
        "val_moderate_cars": moderate_cars(val),
        "final_loss": round(sum(history[-20:]) / 20, 3),
    }
    for mode in ("geometric_mean", "image", "lidar"):
        model.fusion = dataclasses.replace(model.fusion, score=mode)
        record[f"cod_{mode}_clean"] = round(bbox_ap(predict(model, val), val, CLASSES), 2)
        record[f"cod_{mode}_noisy"] = round(bbox_ap(predict(model, noisy_val), val, CLASSES), 2)
    record["projection_clean"] = round(bbox_ap(projection_results(model, val), val, CLASSES), 2)
    record["projection_noisy"] = round(
        bbox_ap(projection_results(model, noisy_val), val, CLASSES), 2
    )
    record["time"] = str(timer)
    print(json.dumps(record))
    with args.out.open("a") as f:
        f.write(json.dumps(record) + "\n")


if __name__ == "__main__":
    main()
