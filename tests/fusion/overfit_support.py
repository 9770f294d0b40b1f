"""Short COD training and in-memory KITTI 2D AP, for the overfit tests and the measurements.

``train_cod(model, frames, steps=...)`` trains on shuffled batches (AdamW, one-cycle), drawing a
fresh calibration noise per sample and step when ``noise`` is given (training-time noise, so
the decoder learns to correct misalignment, not a fixed per-frame offset).
``bbox_ap(results, frames)`` is the devkit's 2D Bbox AP (R40, IoU 0.7 for cars) of
``ConsistentDetections`` through cod_eval's in-memory evaluator.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence

import numpy as np
import torch

from cod_core.geometry import CalibrationNoise, lidar_to_camera_boxes, observation_angle
from cod_core.structures import ConsistentDetections, Frame, collate
from cod_eval.evaluate import KittiEvaluator
from cod_eval.kitti_format import KittiObjects

#: The paper's noise: rotation std 0.01 rad per axis, translation std 0.045 m per axis.
PAPER_NOISE = {"rotation_std": (0.01, 0.01, 0.01), "translation_std": (0.045, 0.045, 0.045)}


def paper_noise(seed: int) -> CalibrationNoise:
    return CalibrationNoise(seed=seed, **PAPER_NOISE)


def with_noise(
    frames: Sequence[Frame], noise: CalibrationNoise | None, tag: str = ""
) -> list[Frame]:
    """The frames with ``calib_used`` perturbed by ``noise`` (drawn per ``frame_id + tag``)."""
    if noise is None:
        return list(frames)
    return [
        dataclasses.replace(f, calib_used=noise.apply(f.calib, f"{f.frame_id}{tag}"))
        for f in frames
    ]


def train_cod(
    model: torch.nn.Module,
    frames: Sequence[Frame],
    *,
    steps: int,
    batch_size: int = 2,
    lr: float = 1e-3,
    detector_lr: float = 3e-3,
    noise: CalibrationNoise | None = None,
    seed: int = 0,
    on_step: Callable[[int, float], None] | None = None,
) -> list[float]:
    """Train ``steps`` batches; returns the total loss per step. BatchNorm statistics of the
    3D detector are recomputed on ``frames`` at the end (as the detectors' overfit does)."""
    from cod_detectors.overfit import recalibrate_batchnorm

    generator = torch.Generator().manual_seed(seed)
    detector_params = list(model.detector3d.parameters())
    ids = {id(p) for p in detector_params}
    other = [p for p in model.parameters() if id(p) not in ids]
    groups = [{"params": other, "lr": lr}]
    if detector_params:
        groups.append({"params": detector_params, "lr": detector_lr})
    optimizer = torch.optim.AdamW(groups, weight_decay=1e-4)
    schedule = torch.optim.lr_scheduler.OneCycleLR(
        optimizer, max_lr=[g["lr"] for g in groups], total_steps=steps, pct_start=0.2
    )
    model.train()
    history, order = [], []
    for step in range(steps):
        if len(order) < batch_size:
            order += torch.randperm(len(frames), generator=generator).tolist()
        chosen, order = order[:batch_size], order[batch_size:]
        picked = with_noise([frames[i] for i in chosen], noise, tag=f":{step}")
        batch = collate(picked, model.input_size)
        losses = model(batch).losses
        total = sum(losses.values())
        optimizer.zero_grad(set_to_none=True)
        total.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        optimizer.step()
        schedule.step()
        history.append(float(total.detach()))
        if on_step is not None:
            on_step(step, history[-1])
    if detector_params:
        recalibrate_batchnorm(model.detector3d, frames, batch_size=batch_size)
    model.eval()
    return history


@torch.no_grad()
def predict(
    model: torch.nn.Module, frames: Sequence[Frame], *, batch_size: int = 4
) -> list[ConsistentDetections]:
    """Eval-mode consistent detections of ``frames`` (targets removed from the batch)."""
    model.eval()
    out: list[ConsistentDetections] = []
    for start in range(0, len(frames), batch_size):
        batch = collate(list(frames[start : start + batch_size]), model.input_size)
        out += model(dataclasses.replace(batch, targets=None)).detections
    return out


def consistent_to_kitti(
    det: ConsistentDetections, frame: Frame, class_names: Sequence[str]
) -> KittiObjects:
    """3D columns through the frame's true calibration, bbox from ``boxes2d``."""
    boxes = det.boxes3d.detach().cpu().double().numpy().reshape(-1, 7)
    n = len(boxes)
    location, dims, ry = lidar_to_camera_boxes(boxes, frame.calib)
    names = [class_names[int(i)] for i in det.labels.tolist()]
    return KittiObjects(
        frame_id=frame.frame_id,
        names=np.array(names, dtype=str) if n else np.zeros((0,), str),
        truncation=np.zeros(n),
        occlusion=np.zeros(n, dtype=np.int64),
        alpha=observation_angle(location, ry) if n else np.zeros(0),
        bbox=det.boxes2d.detach().cpu().double().numpy().reshape(-1, 4),
        dimensions=dims,
        location=location,
        rotation_y=ry,
        score=det.scores.detach().cpu().double().numpy(),
    )


def bbox_ap(
    results: Sequence[ConsistentDetections],
    frames: Sequence[Frame],
    class_names: Sequence[str],
    *,
    class_name: str = "Car",
    difficulty: int = 1,
) -> float:
    """2D Bbox AP R40 (percent) of ``class_name`` at the devkit's strict overlap (Car 0.7)."""
    from cod_detectors.overfit import frame_to_kitti

    evaluator = KittiEvaluator(classes=[class_name], metrics=["bbox"], overlaps="strict")
    for det, frame in zip(results, frames):
        evaluator.process(frame_to_kitti(frame), consistent_to_kitti(det, frame, class_names))
    ap = evaluator.evaluate().get(class_name, "bbox").r40
    if ap is None:
        raise ValueError(f"bbox AP of {class_name} could not be evaluated")
    return float(ap[difficulty])


class Timer:
    """Wall and CPU seconds since creation, for the printed summaries."""

    def __init__(self) -> None:
        self.wall, self.cpu = time.perf_counter(), time.process_time()

    def __str__(self) -> str:
        return f"{time.perf_counter() - self.wall:.0f} s wall, {time.process_time() - self.cpu:.0f} s CPU"


#: 8 dense car-park frames of the synthetic generator (about 9 moderate cars each)
PARKING_SCENE = {"layout": "parking", "cars": (30, 30), "van_fraction": 0.0}
#: fewest moderate cars for which the devkit's R40 AP can reach 100
FULL_R40 = 41


def synthetic_parking_frames(
    root, *, frames: int = 8, seed: int = 0, class_names=("Car",)
) -> list[Frame]:
    """``frames`` synthetic car-park frames written as KITTI under ``root`` and read back."""
    from cod_core.plugins import get_dataset
    from cod_datasets.synthetic import write_synthetic_dataset

    write_synthetic_dataset(
        out_dir=root,
        format="kitti",
        frames=frames,
        seed=seed,
        split={"train": frames},
        **PARKING_SCENE,
    )
    return list(get_dataset("kitti").build(root, "train", class_names=class_names))


def moderate_cars(frames: Sequence[Frame]) -> int:
    """Car labels the devkit counts at moderate difficulty (2D height > 25 px, occlusion <= 1,
    truncation <= 0.3)."""
    from cod_eval.kitti_classes import MAX_OCCLUSION, MAX_TRUNCATION, MIN_HEIGHT

    total = 0
    for f in frames:
        a = f.annotations.to_numpy()
        height = a.boxes2d[:, 3] - a.boxes2d[:, 1]
        names = np.array(a.names, dtype=str)
        total += int(
            (
                (names == "Car")
                & (height > MIN_HEIGHT[1])
                & (a.occlusion <= MAX_OCCLUSION[1])
                & (a.truncation <= MAX_TRUNCATION[1])
            ).sum()
        )
    return total


@torch.no_grad()
def projection_results(
    model: torch.nn.Module, frames: Sequence[Frame]
) -> list[ConsistentDetections]:
    """The projection baseline with ``model``'s own 3D detector."""
    from cod_core.fusion.baselines import projection

    model.eval()
    out: list[ConsistentDetections] = []
    for start in range(0, len(frames), 4):
        batch = collate(list(frames[start : start + 4]), model.input_size)
        batch = dataclasses.replace(batch, targets=None)
        out += projection(model.detector3d(batch).detections, batch)
    return out
