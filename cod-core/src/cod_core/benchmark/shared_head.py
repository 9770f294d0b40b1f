"""``--shared-image-head``: the matching baseline with COD's own top-k image branch as its 2D
detector instead of a separate RT-DETR.

The 3D boxes come from the detector trained alone (as in the default matching baseline); the
2D boxes are the COD model's image-only detections (its top-k, heat-map queries, in original
pixels); :func:`cod_core.fusion.baselines.matching` pairs them. Results are written with the
engine's one writer (:func:`cod_core.engine.write_result_frame`) in DESIGN.md's layout.
"""

from __future__ import annotations

import shutil
import tempfile
import time
from pathlib import Path
from typing import Any

import torch

from cod_core.benchmark.run_directory import atomic_write_json


def _top_k_detections(cod_model: torch.nn.Module, batch: Any) -> list:
    """COD's image-only detections (Detections2D, original pixels) of every sample."""
    return [d.image_only for d in cod_model(batch).detections]


@torch.no_grad()
def predict_matching_shared_head(
    *,
    checkpoint: Path,
    cod_checkpoint: Path,
    out_dir: Path,
    calib_noise: str | None,
    seed: int,
    split: str = "val",
    data_root: str | None = None,
    device: str | None = None,
) -> Path:
    """Write ``out_dir/{data,image_only,label_2}`` and ``meta.json`` of the shared-head matching
    (of the frames under ``data_root``; default the root of ``checkpoint``'s config), with the
    models on ``device`` (as :func:`~cod_core.engine.predict.predict`'s)."""
    from cod_core.engine import load_checkpoint, parse_calibration_noise, write_result_frame
    from cod_core.engine.data import FrameOrder, batches, build_dataset, frame_loader
    from cod_core.engine.distributed import inference_device
    from cod_core.engine.evaluation import batch_frames
    from cod_core.engine.predict import prediction_data_config
    from cod_core.engine.publish import (
        JOURNAL,
        STAGING_PREFIX,
        clean_stale_staging,
        holding,
        publish,
    )
    from cod_core.fusion import baselines
    from cod_eval import write_kitti_file

    lidar, config = load_checkpoint(checkpoint)
    cod, cod_config = load_checkpoint(cod_checkpoint)
    torch_device = inference_device(device or "auto")
    lidar.to(torch_device).eval()
    cod.to(torch_device).eval()
    class_names = tuple(config["model"]["class_names"])
    config = prediction_data_config(config, data_root=data_root)
    noise = parse_calibration_noise(calib_noise, seed=seed)
    frames = build_dataset(config, split, train=False, calibration_noise=noise, seed=seed)
    loader = frame_loader(
        frames,
        batch_size=config["optimization"]["batch_size"],
        input_size=cod.input_size,
        order=FrameOrder(len(frames), shuffle=False, seed=0),
        num_workers=0,
        with_ground_truth=True,
    )
    with holding([out_dir]):  # as cod predict: one writer at a time, a journaled publish
        out_dir.mkdir(parents=True, exist_ok=True)
        clean_stale_staging(out_dir)  # first finishing a publish cut short
        staging = Path(tempfile.mkdtemp(prefix=STAGING_PREFIX, dir=out_dir))
        started = time.time()
        try:
            for batch, ground_truth in batches(loader):
                batch.targets = None
                on_device = batch.to(torch_device)
                detections3d = lidar(on_device).detections
                top_k = _top_k_detections(cod, on_device)
                detections = baselines.matching(detections3d, top_k, on_device)
                for frame, det, gt in zip(batch_frames(batch), detections, ground_truth):
                    write_result_frame(staging, frame, det, class_names)
                    if gt is not None:
                        write_kitti_file(staging / "label_2" / f"{frame.frame_id}.txt", gt)
            atomic_write_json(
                staging / "meta.json",
                {
                    "method": "matching",
                    "image_detector": "COD's top-k image branch (--shared-image-head)",
                    "detector": config["model"]["detector"],
                    "checkpoint": str(checkpoint),
                    "image_checkpoint": str(cod_checkpoint),
                    "image_preset": cod_config["model"]["preset"],
                    "calibration_noise": None if noise is None else noise.to_dict(),
                    "seed": seed,
                    "data_root": config["data"]["root"],
                    "split": split,
                    "frames": len(frames),
                    "seconds": round(time.time() - started, 3),
                    "device": str(torch_device),
                },
            )
            publish(staging, out_dir)
        finally:
            if not (out_dir / JOURNAL).exists():  # else the next prediction finishes it
                shutil.rmtree(staging, ignore_errors=True)
    return out_dir


__all__ = ["predict_matching_shared_head"]
