"""Between COD's :class:`~cod_core.structures.Batch` and RT-DETR's inputs and outputs.

RT-DETR reads ``batch.images`` (B, 3, H, W) in [0, 1] and targets as normalized cxcywh in the
*input* image; COD keeps 2D boxes in *original* pixels with a per-sample scale and offset.
"""

from __future__ import annotations

import torch

from cod_core.rtdetr.box_ops import box_xyxy_to_cxcywh
from cod_core.rtdetr.postprocessor import Detections2D as InputPixelDetections
from cod_core.rtdetr.targets import DetectionTarget
from cod_core.structures import Batch, Detections2D


def rtdetr_targets(batch: Batch) -> list[DetectionTarget]:
    """The trainable 2D ground truth of each sample (labels ≥ 0) as RT-DETR targets.

    Boxes go original pixels → input pixels (``batch.image_scale``/``image_offset``) → normalized
    cxcywh by the input width and height, clipped to the image; degenerate boxes are dropped.
    Each target's ``annotation_index (M,)`` holds the row in ``batch.targets[b]`` it came from
    (target ``j`` of sample ``b`` is annotation ``annotation_index[j]``).
    """
    if batch.images is None:
        raise ValueError("rtdetr_targets: the batch has no images (LiDAR-only frames)")
    complete = batch.complete_targets("rtdetr_targets")  # raises when only some are labelled
    if complete is None:
        raise ValueError("rtdetr_targets: the batch carries no targets")
    height, width = batch.images.shape[-2:]
    scale = torch.tensor(
        [width, height, width, height], dtype=torch.float32, device=batch.images.device
    )
    targets = []
    for index, sample_targets in enumerate(complete):
        annotations = sample_targets.to_tensors(batch.images.device)
        rows = (annotations.labels >= 0).nonzero().flatten()
        boxes = batch.boxes_to_input_pixels(annotations.boxes2d[rows], index) / scale
        boxes = boxes.clamp(0.0, 1.0)
        keep = (boxes[:, 2] > boxes[:, 0]) & (boxes[:, 3] > boxes[:, 1])
        targets.append(
            DetectionTarget(
                boxes=box_xyxy_to_cxcywh(boxes[keep]),
                labels=annotations.labels[rows][keep],
                annotation_index=rows[keep],
            )
        )
    return targets


def detections_to_original_pixels(
    batch: Batch, detections: list[InputPixelDetections]
) -> list[Detections2D]:
    """RT-DETR's per-image detections (input pixels) → :class:`Detections2D` in original pixels."""
    out = []
    for index, det in enumerate(detections):
        boxes = batch.boxes_to_original_pixels(det.boxes, index)
        height, width = (int(v) for v in batch.original_sizes[index])
        if height and width:
            boxes = torch.stack(
                [
                    boxes[:, 0].clamp(0, width - 1),
                    boxes[:, 1].clamp(0, height - 1),
                    boxes[:, 2].clamp(0, width - 1),
                    boxes[:, 3].clamp(0, height - 1),
                ],
                dim=1,
            )
        out.append(
            Detections2D(
                boxes=boxes.detach(), scores=det.scores.detach(), labels=det.labels.detach()
            )
        )
    return out
