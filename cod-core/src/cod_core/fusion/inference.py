"""From the decoder's outputs to :class:`ConsistentDetections`.

Output row ``k`` of a sample is LiDAR query ``i``: its 3D box, the 2D box the decoder
regressed from query ``i`` and the image score of query ``i`` for the 3D box's class, the two
scores combined (:func:`~cod_core.fusion.scoring.combine_scores`); its id is ``i``. A query
whose box projects nowhere into the image gives no row (its id is skipped, so ids stay
unique). The image-only detections are the top-k detections above a score threshold whose 2D
IoU with every LiDAR query's output box is below ``image_only_iou``: no object is reported
twice.
"""

from __future__ import annotations

import torch

from cod_core.fusion.config import FusionConfig
from cod_core.fusion.queries import LidarQueries
from cod_core.fusion.scoring import combine_scores
from cod_core.mixed_precision import float32_region
from cod_core.rtdetr.box_ops import pairwise_box_iou
from cod_core.rtdetr.outputs import RTDETROutput
from cod_core.rtdetr.postprocessor import RTDETRPostProcessor
from cod_core.structures import Batch, ConsistentDetections, Detections2D

__all__ = ["consistent_detections", "empty_consistent"]


def empty_consistent(device: torch.device | str) -> ConsistentDetections:
    """A sample without any detection."""
    return ConsistentDetections(
        boxes3d=torch.zeros((0, 7), device=device),
        boxes2d=torch.zeros((0, 4), device=device),
        scores=torch.zeros((0,), device=device),
        labels=torch.zeros((0,), dtype=torch.int64, device=device),
        ids=torch.zeros((0,), dtype=torch.int64, device=device),
        image_only=Detections2D.empty(device),
    )


@torch.no_grad()
@float32_region()
def consistent_detections(
    batch: Batch,
    queries: LidarQueries,
    outputs: RTDETROutput,
    postprocessor: RTDETRPostProcessor,
    config: FusionConfig,
) -> list[ConsistentDetections]:
    """One :class:`ConsistentDetections` per sample (see the module docstring)."""
    if outputs.extra is None:
        raise ValueError("the decoder outputs carry no LiDAR queries")
    logits, boxes = outputs.extra.layer(-1)  # (B, Q, C), (B, Q, 4) normalized cxcywh
    h, w = outputs.image_size
    scale = boxes.new_tensor([w, h, w, h])
    cx, cy, bw, bh = boxes.unbind(-1)
    pixels = torch.stack([cx - bw / 2, cy - bh / 2, cx + bw / 2, cy + bh / 2], dim=-1) * scale
    num_classes = logits.shape[-1]
    image_scores = logits.sigmoid().gather(
        -1, queries.labels.clamp(0, num_classes - 1).unsqueeze(-1)
    )[..., 0]
    topk = postprocessor(outputs)
    results = []
    for b in range(len(batch)):
        rows = queries.valid[b].nonzero().flatten()
        lidar_pixels = pixels[b, rows]
        labels = queries.labels[b, rows]
        image_score = image_scores[b, rows]
        lidar_2d = _to_original(batch, b, lidar_pixels, image_score, labels)
        det = topk[b]
        keep = det.scores > config.image_only_score_threshold
        if rows.numel() and keep.any():
            overlap = pairwise_box_iou(det.boxes, lidar_pixels)[0].amax(dim=1)
            keep &= overlap < config.image_only_iou
        results.append(
            ConsistentDetections(
                boxes3d=queries.boxes3d[b, rows],
                boxes2d=lidar_2d.boxes,
                scores=combine_scores(queries.scores[b, rows], image_score, config.score),
                labels=labels,
                ids=rows.clone(),
                image_only=_to_original(
                    batch, b, det.boxes[keep], det.scores[keep], det.labels[keep]
                ),
            )
        )
    return results


def _to_original(
    batch: Batch, index: int, boxes: torch.Tensor, scores: torch.Tensor, labels: torch.Tensor
) -> Detections2D:
    """Input-pixel boxes ``(K, 4)`` of sample ``index`` → original pixels, clipped to the
    image."""
    boxes = batch.boxes_to_original_pixels(boxes, index)
    height, width = (int(v) for v in batch.original_sizes[index])
    if height and width:
        limit = boxes.new_tensor([width - 1, height - 1, width - 1, height - 1])
        boxes = torch.minimum(boxes.clamp(min=0), limit)
    return Detections2D(boxes=boxes.detach(), scores=scores.detach(), labels=labels.detach())
