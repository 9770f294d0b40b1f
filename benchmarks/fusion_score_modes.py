"""Compare COD's final-score modes (``FusionConfig.score``) on held-out frames.

Re-predicts one trained COD checkpoint with each score mode, noise-free and under the
``paper`` calibration noise, and prints Car moderate R40 Bbox AP (IoU 0.7) and 3D AP (IoU 0.5
and 0.7). Measure on a data set the benchmark does not report (``cod run`` reports synthetic
seed 0), for example:

    cod data synth --out /tmp/heldout_s1 --frames 200 --seed 1
    python benchmarks/fusion_score_modes.py runs/pillarnet/train/cod/checkpoints/last.pt \\
        /tmp/heldout_s1 /tmp/score_modes
"""

from __future__ import annotations

import dataclasses
import importlib
import json
import sys
from pathlib import Path

import torch

from cod_eval import evaluate_kitti

MODES = ("geometric_mean", "image", "lidar")


def main(checkpoint: Path, data_root: Path, out: Path) -> dict[str, dict[str, float]]:
    torch.set_num_threads(1)
    predict_module = importlib.import_module("cod_core.engine.predict")
    load_checkpoint = predict_module.load_checkpoint
    results: dict[str, dict[str, float]] = {}
    try:
        for mode in MODES:

            def with_score(path, _mode=mode):
                model, config = load_checkpoint(path)
                if hasattr(model, "fusion"):
                    model.fusion = dataclasses.replace(model.fusion, score=_mode)
                return model, config

            predict_module.load_checkpoint = with_score
            for noise in ("none", "paper"):
                target = out / f"{mode}-{noise}"
                predict_module.predict(
                    checkpoint=checkpoint, out_dir=target, method="cod", data_root=data_root,
                    dataset="kitti", calib_noise=noise, seed=0, progress=False,
                )  # fmt: skip
                strict = evaluate_kitti(target / "label_2", target / "data", classes=["Car"])
                loose = evaluate_kitti(
                    target / "label_2", target / "data", classes=["Car"], overlaps="loose"
                )
                results[f"{mode}-{noise}"] = {
                    "bbox_iou0.7_moderate": strict.get("Car", "bbox").r40[1],
                    "3d_iou0.7_moderate": strict.get("Car", "3d").r40[1],
                    "3d_iou0.5_moderate": loose.get("Car", "3d").r40[1],
                }
    finally:
        predict_module.load_checkpoint = load_checkpoint
    return results


if __name__ == "__main__":
    if len(sys.argv) != 4:
        sys.exit("usage: fusion_score_modes.py CHECKPOINT DATA_ROOT OUT_DIR")
    print(json.dumps(main(Path(sys.argv[1]), Path(sys.argv[2]), Path(sys.argv[3])), indent=1))
