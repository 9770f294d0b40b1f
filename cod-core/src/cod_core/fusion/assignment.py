"""Training queries: 3D detections matched one-to-one to the ground truth (the paper's eqs. 1–5).

For one sample: the detections at or above ``train_score_threshold`` (at most
``max_lidar_queries``, highest first) whose reference box lies in the image are the
candidates; the objects are the sample's RT-DETR targets (trainable, with a 2D box in the
image). Cost = distance between box centres (metres, LiDAR frame); a pair of different
classes, or farther apart than the class's gate when ``gate`` is on, is forbidden; the
Hungarian algorithm (scipy) picks the pairs. Matched detections become queries, query ``i``
supervised by its object's 2D box and class directly. When no detection matches (early
training) the sample's objects stand in: their ground-truth 3D boxes, jittered, become its
queries. With ``fill_unmatched``, the objects no detection is matched to get such a jittered
stand-in query too, every step (so a class the 3D detector finds late or rarely still trains
the LiDAR-query path). With ``negatives``, unmatched candidates are queries too, trained
towards background.
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment
from torch import Tensor

from cod_core.fusion.config import FusionConfig
from cod_core.fusion.queries import LidarQueries, SampleQueries, pad_queries, top_detections
from cod_core.mixed_precision import float32_region
from cod_core.rtdetr.targets import DetectionTarget
from cod_core.structures import Annotations, Batch, Detections3D

__all__ = ["jitter_boxes", "match_by_centre", "training_queries"]

#: Cost given to a forbidden pair (any allowed pair costs less: centres lie within the range).
FORBIDDEN = 1e6


def match_by_centre(
    det_boxes: Tensor,
    det_labels: Tensor,
    gt_boxes: Tensor,
    gt_labels: Tensor,
    gates: Tensor,
) -> tuple[Tensor, Tensor]:
    """Hungarian pairs ``(det_index (K,), gt_index (K,))`` on centre distance.

    ``det_boxes (N, 7)``, ``gt_boxes (M, 7)`` LiDAR boxes; ``gates (C,)`` per-class maximum
    distance (``inf`` = no gate). A pair of different labels or beyond the gate of its class
    is never returned.
    """
    device = det_boxes.device
    empty = torch.zeros(0, dtype=torch.int64, device=device)
    if det_boxes.shape[0] == 0 or gt_boxes.shape[0] == 0:
        return empty, empty.clone()
    distance = torch.cdist(det_boxes[:, :3].double(), gt_boxes[:, :3].double())
    same_class = det_labels[:, None] == gt_labels[None, :]
    within = distance <= gates.to(device=device, dtype=torch.float64)[gt_labels][None, :]
    allowed = same_class & within
    cost = torch.where(allowed, distance, torch.full_like(distance, FORBIDDEN))
    rows, cols = linear_sum_assignment(cost.cpu().numpy().astype(np.float64))
    rows_t = torch.as_tensor(rows, dtype=torch.int64, device=device)
    cols_t = torch.as_tensor(cols, dtype=torch.int64, device=device)
    keep = allowed[rows_t, cols_t]
    return rows_t[keep], cols_t[keep]


def jitter_boxes(
    boxes: Tensor, config: FusionConfig, generator: torch.Generator | None = None
) -> Tensor:
    """``boxes (M, 7)`` with normal jitter on the centre (metres), the size (relative) and
    the yaw (radians), as configured."""
    if boxes.shape[0] == 0:
        return boxes.clone()

    def normal(*shape: int) -> Tensor:
        return torch.randn(shape, generator=generator).to(boxes.device, boxes.dtype)

    m = boxes.shape[0]
    out = boxes.clone()
    out[:, :3] += normal(m, 3) * config.fallback_centre_std
    out[:, 3:6] *= (1.0 + normal(m, 3) * config.fallback_size_std).clamp(min=0.5)
    out[:, 6] += normal(m) * config.fallback_yaw_std
    return out


def _sample_queries(
    detections: Detections3D,
    annotations: Annotations,
    target: DetectionTarget,
    batch: Batch,
    index: int,
    config: FusionConfig,
    gates: Tensor,
    generator: torch.Generator | None,
) -> SampleQueries:
    device = detections.boxes.device
    rows = top_detections(
        detections, threshold=config.train_score_threshold, limit=config.max_lidar_queries
    )
    candidates = SampleQueries.from_boxes(
        boxes3d=detections.boxes[rows],
        scores=detections.scores[rows],
        labels=detections.labels[rows],
        source=rows,
        target=torch.full_like(rows, -1),
        batch=batch,
        index=index,
        config=config,
    )
    usable = candidates.valid.nonzero().flatten()
    if target.annotation_index is None:
        raise ValueError("training queries need targets from rtdetr_targets (annotation_index)")
    gt_boxes = annotations.boxes3d[target.annotation_index].to(device).float()
    det_i, gt_j = match_by_centre(
        candidates.boxes3d[usable], candidates.labels[usable], gt_boxes, target.labels, gates
    )
    if det_i.numel() == 0 and len(target) > 0:
        return _fallback_queries(gt_boxes, target, batch, index, config, generator)
    matched = usable[det_i]
    chosen = matched
    targets = gt_j
    if config.negatives:
        unmatched = usable[~torch.isin(usable, matched)]
        chosen = torch.cat([matched, unmatched])
        targets = torch.cat([gt_j, torch.full_like(unmatched, -1)])
    queries = SampleQueries(
        boxes3d=candidates.boxes3d[chosen],
        scores=candidates.scores[chosen],
        labels=candidates.labels[chosen],
        reference=candidates.reference[chosen],
        valid=candidates.valid[chosen],
        source=candidates.source[chosen],
        target=targets,
    )
    if config.fill_unmatched:
        room = config.max_lidar_queries - len(queries)
        missing = torch.ones(len(target), dtype=torch.bool, device=device)
        missing[gt_j] = False
        missing_rows = missing.nonzero().flatten()[: max(room, 0)]
        if missing_rows.numel():
            fill = _stand_in_queries(
                gt_boxes[missing_rows],
                target.labels[missing_rows],
                missing_rows,
                batch,
                index,
                config,
                generator,
                scores=_stand_in_scores(missing_rows.numel(), config, generator).to(device),
            )
            queries = _concat_queries(queries, fill)
    return queries


def _stand_in_scores(count: int, config: FusionConfig, generator: torch.Generator | None) -> Tensor:
    """Scores of ``fill_unmatched`` stand-ins: uniform in ``[train_score_threshold, 1]``, the
    range of real query scores, so the score channel of the content cannot tell a stand-in
    from a detection."""
    low = min(config.train_score_threshold, 1.0)
    return low + (1.0 - low) * torch.rand(count, generator=generator)


def _concat_queries(first: SampleQueries, second: SampleQueries) -> SampleQueries:
    return SampleQueries(
        **{
            name: torch.cat([getattr(first, name), getattr(second, name)])
            for name in ("boxes3d", "scores", "labels", "reference", "valid", "source", "target")
        }
    )


def _fallback_queries(
    gt_boxes: Tensor,
    target: DetectionTarget,
    batch: Batch,
    index: int,
    config: FusionConfig,
    generator: torch.Generator | None,
) -> SampleQueries:
    """The sample's objects as queries: jittered ground-truth 3D boxes, score 1."""
    m = gt_boxes.shape[0]
    rows = torch.arange(m, dtype=torch.int64, device=gt_boxes.device)
    return _stand_in_queries(gt_boxes, target.labels, rows, batch, index, config, generator)


def _stand_in_queries(
    gt_boxes: Tensor,
    labels: Tensor,
    target_rows: Tensor,
    batch: Batch,
    index: int,
    config: FusionConfig,
    generator: torch.Generator | None,
    scores: Tensor | None = None,
) -> SampleQueries:
    """Jittered ground-truth boxes ``(M, 7)`` as queries supervised by ``target_rows``; score 1
    unless ``scores`` are given. Boxes that project nowhere are dropped."""
    m = gt_boxes.shape[0]
    device = gt_boxes.device
    jittered = jitter_boxes(gt_boxes, config, generator)
    queries = SampleQueries.from_boxes(
        boxes3d=jittered,
        scores=torch.ones(m, device=device) if scores is None else scores,
        labels=labels,
        source=torch.full((m,), -1, dtype=torch.int64, device=device),
        target=target_rows,
        batch=batch,
        index=index,
        config=config,
    )
    # a jittered box that no longer projects into the image is dropped (its object is not
    # supervised through this branch this step)
    keep = queries.valid.nonzero().flatten()
    return SampleQueries(
        boxes3d=queries.boxes3d[keep],
        scores=queries.scores[keep],
        labels=queries.labels[keep],
        reference=queries.reference[keep],
        valid=queries.valid[keep],
        source=queries.source[keep],
        target=queries.target[keep],
    )


def class_gates(class_names: tuple[str, ...], config: FusionConfig) -> Tensor:
    """``(C,)`` float64 gate distance per class (``inf`` when the gate is off)."""
    return torch.tensor([config.gate_for(name) for name in class_names], dtype=torch.float64)


@float32_region()  # geometry and matching in float32 under autocast
def training_queries(
    detections: list[Detections3D],
    batch: Batch,
    targets: list[DetectionTarget],
    *,
    class_names: tuple[str, ...],
    config: FusionConfig,
    generator: torch.Generator | None = None,
) -> LidarQueries:
    """Training queries of every sample (see the module docstring); ``targets`` from
    :func:`~cod_core.rtdetr.batch_adapter.rtdetr_targets` of the same batch, so that a
    query's ``target`` indexes the criterion's targets."""
    if batch.targets is None:
        raise ValueError("training queries need a batch with targets")
    gates = class_gates(class_names, config)
    samples = [
        _sample_queries(det, ann, tgt, batch, index, config, gates, generator)
        for index, (det, ann, tgt) in enumerate(zip(detections, batch.targets, targets))
    ]
    return pad_queries(samples, batch.device)
