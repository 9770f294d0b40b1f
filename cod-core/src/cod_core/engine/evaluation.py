"""Evaluation of a model on a split, in memory: KITTI AP and Consistency Precision through
cod-eval, on the KITTI objects exactly as the result files would read (``as_written``).

Each rank evaluates its shard of the frames; rank 0 gathers the per-frame KITTI objects and
computes the metrics. Metric names: ``ap/<class>/<bbox|bev|3d|aos>/<easy|moderate|hard>``
(R40, percent), ``map/<metric>/<difficulty>`` (mean over the classes), ``cp/<class>`` and
``cp/mean`` (``cod`` and ``lidar`` models; a bare 3D detector's 2D box is the projection of
its corners through the true calibration).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
import torch
from torch import nn

from cod_core.engine.data import FrameOrder, batches, frame_loader
from cod_core.engine.distributed import DistContext, gather_to_rank0
from cod_core.engine.models import input_size
from cod_core.kitti_objects import as_written, detections_to_kitti, image_only_to_kitti
from cod_core.structures import Batch, Frame
from cod_eval import evaluate_cp_frames, evaluate_kitti_frames
from cod_eval.kitti_classes import DIFFICULTIES, SUPPORTED_CLASSES
from cod_eval.kitti_format import KittiObjects

__all__ = [
    "auto_metric",
    "batch_frames",
    "check_metric_name",
    "evaluate_model",
    "metrics_of",
    "not_held_out",
    "result_objects",
    "shared_frames",
]


def shared_frames(train: Any, val: Any) -> set[str] | None:
    """The frame ids in both splits; None when a split does not name its frames (a plugin
    dataset without ``frame_ids``)."""
    train_ids, val_ids = getattr(train, "frame_ids", None), getattr(val, "frame_ids", None)
    if train_ids is None or val_ids is None:
        return None
    return set(map(str, train_ids)) & set(map(str, val_ids))


def not_held_out(train: Any, val: Any) -> str | None:
    """A warning when the ``val`` frames include ``train`` frames (split lists that overlap, or
    a root without split lists, which puts every frame in both), else None. ``cod run`` refuses
    such a root; ``cod train`` warns, as its evaluations then score frames it trains on."""
    shared = shared_frames(train, val)
    if not shared:
        return None
    return (f"{len(shared)} of the {len(val)} val frames are train frames too (first: "
            f"{min(shared)}): the evaluations score frames the model trains on")  # fmt: skip


def auto_metric(kind: str) -> str:
    """The default best-checkpoint metric of a model kind."""
    return "map/bbox/moderate" if kind == "image" else "map/3d/moderate"


def batch_frames(batch: Batch) -> list[Frame]:
    """Point-free frames carrying each sample's id and calibrations (for the conversions)."""
    return [
        Frame(
            frame_id=fid,
            points=np.zeros((0, 4), np.float32),
            image=None,
            calib=calib,
            calib_used=used,
        )
        for fid, calib, used in zip(batch.frame_ids, batch.calib, batch.calib_used)
    ]


def result_objects(
    kind: str, detections: Sequence[Any], batch: Batch, class_names: Sequence[str]
) -> list[KittiObjects]:
    """Each sample's detections as KITTI result objects (as the result file would read)."""
    frames = batch_frames(batch)
    if kind == "image":
        return [
            as_written(image_only_to_kitti(d, f.frame_id, class_names))
            for d, f in zip(detections, frames)
        ]
    return [as_written(detections_to_kitti(d, f, class_names)) for d, f in zip(detections, frames)]


def metrics_of(
    gt: Sequence[KittiObjects], dt: Sequence[KittiObjects], *, kind: str, class_names: Sequence[str]
) -> dict[str, float]:
    """Flat metric dict (see the module docstring) of matched frame lists."""
    classes = [c for c in class_names if c in SUPPORTED_CLASSES]
    if not classes:
        return {}
    metrics = ("bbox",) if kind == "image" else ("bbox", "bev", "3d", "aos")
    result = evaluate_kitti_frames(gt, dt, classes=classes, metrics=metrics)
    out: dict[str, float] = {}
    for metric in metrics:
        for c in classes:
            r40 = result.get(c, metric).r40
            for d, name in enumerate(DIFFICULTIES):
                if r40 is not None:
                    out[f"ap/{c}/{metric}/{name}"] = float(r40[d])
        mean = result.mean_ap(metric)
        if mean is not None:
            for d, name in enumerate(DIFFICULTIES):
                out[f"map/{metric}/{name}"] = float(mean[d])
    if kind != "image":
        cp = evaluate_cp_frames(gt, dt, classes=classes)
        for c in classes:
            out[f"cp/{c}"] = float(cp[c].cp)
        out["cp/mean"] = float(np.mean([cp[c].cp for c in classes]))
    return out


@torch.no_grad()
def evaluate_model(
    model: nn.Module,
    frames: Sequence[Frame],
    *,
    kind: str,
    class_names: Sequence[str],
    context: DistContext,
    batch_size: int,
    num_workers: int,
    max_frames: int = 0,
    on_batch: Callable[[int], None] | None = None,
) -> dict[str, float] | None:
    """Metrics of ``model`` (eval mode, no targets) on ``frames``: on rank 0 the dict, on the
    other ranks None. The model is left in eval mode."""
    model.eval()
    n = min(len(frames), max_frames) if max_frames > 0 else len(frames)
    order = FrameOrder(n, shuffle=False, seed=0, rank=context.rank, world=context.world)
    loader = frame_loader(
        frames,
        batch_size=batch_size,
        input_size=input_size(model),
        order=order,
        num_workers=num_workers,
        with_ground_truth=True,
    )
    pairs: list[tuple[KittiObjects, KittiObjects]] = []
    for batch, gt in batches(loader):
        batch.targets = None
        detections = model(batch.to(context.device)).detections
        dt = result_objects(kind, detections, batch, class_names)
        pairs += list(zip(gt, dt))
        if on_batch is not None:
            on_batch(len(gt))
    gathered = gather_to_rank0(context, pairs)
    if gathered is None:
        return None
    gathered.sort(key=lambda pair: pair[0].frame_id)
    return metrics_of(
        [g for g, _ in gathered], [d for _, d in gathered], kind=kind, class_names=class_names
    )


def check_metric_name(name: str, *, kind: str, class_names: Sequence[str]) -> None:
    """Raise ConfigError unless ``name`` is a metric :func:`metrics_of` computes for ``kind``."""
    from cod_core.engine.config import ConfigError

    metrics = ("bbox",) if kind == "image" else ("bbox", "bev", "3d", "aos")
    classes = [c for c in class_names if c in SUPPORTED_CLASSES]
    known = {f"map/{m}/{d}" for m in metrics for d in DIFFICULTIES}
    known |= {f"ap/{c}/{m}/{d}" for c in classes for m in metrics for d in DIFFICULTIES}
    if kind != "image":
        known |= {f"cp/{c}" for c in classes} | {"cp/mean"}
    if name not in known:
        raise ConfigError(
            f"eval.metric {name!r} is not computed for a {kind} model; e.g. "
            f"{', '.join(sorted(known)[:4])} (ap/<class>/<bbox|bev|3d|aos>/<difficulty>, "
            "map/<metric>/<difficulty>, cp/<class>, cp/mean)"
        )


def metric_value(metrics: Mapping[str, float], name: str) -> float:
    """``metrics[name]``, with a clear error listing the names when it is not there."""
    if name not in metrics:
        known = ", ".join(sorted(metrics)[:12])
        raise KeyError(f"eval.metric {name!r} not computed (some computed: {known}, ...)")
    return float(metrics[name])
