"""A short training check for any Detector3D: train on a few frames, then KITTI 3D AP on them.

No data loader, no checkpoints, no logging: the full training lives in
:mod:`cod_core.engine.trainer`. Used by the overfit tests and handy when writing a new detector
plugin (``cod_detectors.overfit`` re-exports it):

    model = get_detector("pointpillars").create("tiny", class_names=("Car",))
    history = train_steps(model, frames, steps=300)
    ap = kitti_ap(model, frames)          # Car, 3D, moderate, R40, IoU 0.5 (percent)

Frames and detections become KITTI objects through :mod:`cod_core.kitti_objects` (the one
conversion; ``frame_to_kitti`` and ``detections_to_kitti`` are re-exported here): boxes go to
KITTI camera labels through each frame's own calibration, detections get the 2D box of their
projected corners, so that the KITTI difficulty filters (box height) apply to them as to the
labels, and both are evaluated as their KITTI files would read back (``as_written``).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch

from cod_core.engine.batchnorm import recalibrate_batchnorm as _recalibrate
from cod_core.kitti_objects import as_written, detections_to_kitti, frame_to_kitti
from cod_core.structures import Detections3D, Frame, collate
from cod_eval.evaluate import KittiEvaluator

__all__ = [
    "detections_to_kitti",
    "frame_to_kitti",
    "kitti_ap",
    "predict_frames",
    "recalibrate_batchnorm",
    "train_steps",
]


@torch.no_grad()
def predict_frames(
    model: torch.nn.Module, frames: Sequence[Frame], *, batch_size: int = 4
) -> list[Detections3D]:
    """Eval-mode detections of ``frames`` (the model is left in eval mode)."""
    model.eval()
    out: list[Detections3D] = []
    for start in range(0, len(frames), batch_size):
        batch = collate(list(frames[start : start + batch_size]), None)
        batch.targets = None
        out += model(batch).detections
    return out


def kitti_ap(
    model: torch.nn.Module,
    frames: Sequence[Frame],
    *,
    class_name: str = "Car",
    metric: str = "3d",
    difficulty: int = 1,
    overlaps: str = "loose",
) -> float:
    """AP R40 (percent) of ``model`` on ``frames``; defaults: Car 3D moderate at IoU 0.5."""
    detections = predict_frames(model, frames)
    evaluator = KittiEvaluator(classes=[class_name], metrics=[metric], overlaps=overlaps)
    for frame, det in zip(frames, detections):
        evaluator.process(
            as_written(frame_to_kitti(frame)),
            as_written(detections_to_kitti(det, frame, model.class_names)),
        )
    ap = evaluator.evaluate().get(class_name, metric).r40
    if ap is None:
        raise ValueError(f"KITTI {metric} AP of {class_name} could not be evaluated")
    return float(ap[difficulty])


def recalibrate_batchnorm(
    model: torch.nn.Module, frames: Sequence[Frame], *, batch_size: int = 2
) -> None:
    """Precise BatchNorm statistics over ``frames``
    (:func:`cod_core.engine.batchnorm.recalibrate_batchnorm`); the model is left in eval mode."""
    batches = (
        collate(list(frames[start : start + batch_size]), None)
        for start in range(0, len(frames), batch_size)
    )
    _recalibrate(model, batches)


def train_steps(
    model: torch.nn.Module,
    frames: Sequence[Frame],
    *,
    steps: int,
    batch_size: int = 2,
    lr: float = 3e-3,
    weight_decay: float = 0.01,
    seed: int = 0,
    precise_bn: bool = True,
    autocast_dtype: torch.dtype | None = None,
) -> list[float]:
    """AdamW with one-cycle learning rate for ``steps`` batches of shuffled ``frames``.

    With ``precise_bn`` the BatchNorm statistics are recomputed on ``frames`` at the end
    (:func:`recalibrate_batchnorm`). ``autocast_dtype`` (bfloat16 or float16) runs each
    forward under CPU autocast, as the engine's mixed precision does on CUDA (tests of that
    path; float16 without a gradient scaler). Returns the total loss of every step.
    """
    generator = torch.Generator().manual_seed(seed)
    model.train()
    optimizer = torch.optim.AdamW(model.parameters(), lr=lr, weight_decay=weight_decay)
    schedule = torch.optim.lr_scheduler.OneCycleLR(
        optimizer, max_lr=lr, total_steps=steps, pct_start=0.3
    )
    history: list[float] = []
    order: list[int] = []
    for _ in range(steps):
        if len(order) < batch_size:
            order += torch.randperm(len(frames), generator=generator).tolist()
        chosen, order = order[:batch_size], order[batch_size:]
        batch = collate([frames[i] for i in chosen], None)
        with torch.autocast("cpu", dtype=autocast_dtype or torch.bfloat16,
                            enabled=autocast_dtype is not None):  # fmt: skip
            losses = model(batch).losses
        total = sum(losses.values())
        optimizer.zero_grad(set_to_none=True)
        total.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 10.0)
        optimizer.step()
        schedule.step()
        history.append(float(total.detach()))
    if precise_bn:
        recalibrate_batchnorm(model, frames, batch_size=batch_size)
    return history
