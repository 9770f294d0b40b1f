"""Contrastive denoising queries (DINO / RT-DETR).

Ground-truth boxes are copied into groups; each group holds every object twice: a positive
copy (corners moved by less than half the box size × ``box_noise_scale``) that should be
reconstructed, and a negative copy (moved by between one and two half sizes) that should be
rejected as background. Labels are flipped to a random class with probability
``label_noise_ratio / 2``. Images with fewer objects than the batch maximum are padded with the
"no class" embedding. Boxes are normalized cxcywh in the input image.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn

from .box_ops import box_cxcywh_to_xyxy, box_xyxy_to_cxcywh, inverse_sigmoid
from .outputs import DenoisingMeta
from .targets import DetectionTarget

__all__ = ["DenoisingQueries", "build_denoising_queries", "jitter_box_corners"]


@dataclass(kw_only=True)
class DenoisingQueries:
    """``content (B, N, D)``, ``reference_logits (B, N, 4)`` (inverse sigmoid of noised
    cxcywh boxes), ``labels (B, N)`` the (noised) class fed in (``num_classes`` = padding),
    ``meta`` the layout."""

    content: Tensor
    reference_logits: Tensor
    labels: Tensor
    meta: DenoisingMeta


def jitter_box_corners(
    boxes: Tensor,
    negative: Tensor,
    box_noise_scale: float = 1.0,
    generator: torch.Generator | None = None,
) -> Tensor:
    """Noised corners ``(..., 4)`` xyxy (not clipped) of ``boxes (..., 4)`` cxcywh.

    Every corner coordinate moves by ``± u · half_size · box_noise_scale`` (half the box
    width for x, height for y) with ``u ~ U[0, 1)`` where ``negative (...)`` is False and
    ``u ~ U[1, 2)`` where it is True. A negative box may come out inverted (x1 > x2); it then
    collapses to zero size once converted back to cxcywh.
    """
    corners = box_cxcywh_to_xyxy(boxes)
    half = boxes[..., 2:] * (0.5 * box_noise_scale)
    half = torch.cat([half, half], dim=-1)
    sign = (
        torch.randint(0, 2, tuple(boxes.shape), generator=generator, device=boxes.device) * 2.0
        - 1.0
    )
    u = torch.rand(tuple(boxes.shape), generator=generator, device=boxes.device)
    u = u + negative[..., None].to(u.dtype)
    return corners + sign * u * half


def build_denoising_queries(
    targets: list[DetectionTarget],
    *,
    num_classes: int,
    class_embed: nn.Embedding,
    num_denoising: int = 100,
    label_noise_ratio: float = 0.5,
    box_noise_scale: float = 1.0,
    generator: torch.Generator | None = None,
    pad_empty: bool = False,
) -> DenoisingQueries | None:
    """Noised ground-truth queries in ``max(1, num_denoising // max_gt)`` groups.

    Returns None when ``num_denoising <= 0``, and when no image of the batch has an object
    unless ``pad_empty``: then one padded slot per group stands in for the missing objects
    (``meta.has_objects`` False), so the batch runs the same graph as any other — what
    distributed training needs (every rank must use every parameter); the criterion weights
    such a group's losses by zero. ``class_embed`` maps labels ``0..num_classes`` (the last
    one padding) to ``(D,)``.
    """
    if num_denoising <= 0:
        return None
    counts = [len(t) for t in targets]
    max_gt = max(counts, default=0)
    has_objects = max_gt > 0
    if not has_objects and not pad_empty:
        return None
    max_gt = max(max_gt, 1)
    device = targets[0].boxes.device
    b = len(targets)
    num_groups = max(1, num_denoising // max_gt)
    group_size = 2 * max_gt
    total = group_size * num_groups

    labels = torch.full((b, max_gt), num_classes, dtype=torch.int64, device=device)
    boxes = torch.zeros((b, max_gt, 4), device=device)
    real = torch.zeros((b, max_gt), dtype=torch.bool, device=device)
    for i, t in enumerate(targets):
        n = len(t)
        labels[i, :n] = t.labels
        boxes[i, :n] = t.boxes
        real[i, :n] = True
    # tile to [pos | neg] per group
    labels = labels.repeat(1, 2 * num_groups)
    boxes = boxes.repeat(1, 2 * num_groups, 1)
    real = real.repeat(1, 2 * num_groups)
    negative = torch.zeros((b, group_size, 1), device=device)
    negative[:, max_gt:] = 1.0
    negative = negative.repeat(1, num_groups, 1)

    positive_index = []
    for n in counts:
        idx = [g * group_size + j for g in range(num_groups) for j in range(n)]
        positive_index.append(torch.as_tensor(idx, dtype=torch.int64, device=device))

    def rand(shape: tuple[int, ...]) -> Tensor:
        return torch.rand(shape, generator=generator, device=device)

    if label_noise_ratio > 0:
        flip = (rand(tuple(labels.shape)) < label_noise_ratio * 0.5) & real
        random_labels = torch.randint(
            0, num_classes, tuple(labels.shape), generator=generator, device=device
        )
        labels = torch.where(flip, random_labels, labels)

    if box_noise_scale > 0:
        corners = jitter_box_corners(boxes, negative[..., 0] > 0, box_noise_scale, generator)
        boxes = box_xyxy_to_cxcywh(corners.clamp(0.0, 1.0))
    reference_logits = inverse_sigmoid(boxes)

    meta = DenoisingMeta(
        num_groups=num_groups,
        group_size=group_size,
        num_queries=total,
        positive_index=positive_index,
        has_objects=has_objects,
    )
    return DenoisingQueries(
        content=class_embed(labels), reference_logits=reference_logits, labels=labels, meta=meta
    )
