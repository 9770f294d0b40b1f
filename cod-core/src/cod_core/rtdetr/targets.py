"""Ground-truth targets as RT-DETR reads them.

One target per image: ``boxes (M, 4)`` normalized ``cxcywh`` (centre and size divided by the
input image width/height, so in ``[0, 1]``) and ``labels (M,)`` int64 class indices in
``[0, num_classes)``. ``M`` may be zero.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import torch
from torch import Tensor

__all__ = ["DetectionTarget", "TargetError", "as_detection_targets"]


class TargetError(ValueError):
    """A target is malformed (wrong shape, out-of-range box or label, wrong count)."""


@dataclass(kw_only=True)
class DetectionTarget:
    """``boxes (M, 4)`` normalized cxcywh in the input image, ``labels (M,)`` int64.

    ``annotation_index (M,)`` int64, when set, is the row of each target in the sample's
    full :class:`~cod_core.structures.Annotations` (what
    :func:`~cod_core.rtdetr.batch_adapter.rtdetr_targets` keeps, maps back), so a caller's
    assignment to annotations translates into criterion target indices.
    """

    boxes: Tensor
    labels: Tensor
    annotation_index: Tensor | None = None

    def __len__(self) -> int:
        return int(self.labels.shape[0])


def _field(target: Any, name: str) -> Any:
    if isinstance(target, Mapping):
        if name not in target:
            raise TargetError(f"target has no {name!r} entry (keys: {sorted(target)})")
        return target[name]
    if not hasattr(target, name):
        raise TargetError(f"target of type {type(target).__name__} has no attribute {name!r}")
    return getattr(target, name)


def as_detection_targets(
    targets: Sequence[Any],
    *,
    batch_size: int,
    num_classes: int,
    device: torch.device | str,
) -> list[DetectionTarget]:
    """Validate and convert per-image targets (dicts or objects with ``boxes``/``labels``).

    Raises :class:`TargetError` with a one-line message on any malformed entry.
    """
    if len(targets) != batch_size:
        raise TargetError(f"got {len(targets)} targets for a batch of {batch_size} images")
    out: list[DetectionTarget] = []
    for i, target in enumerate(targets):
        boxes = torch.as_tensor(_field(target, "boxes"), dtype=torch.float32, device=device)
        labels = torch.as_tensor(_field(target, "labels"), device=device)
        if boxes.numel() == 0:
            boxes = boxes.reshape(0, 4)
        if boxes.ndim != 2 or boxes.shape[1] != 4:
            raise TargetError(f"target {i}: boxes must be (M, 4), got {tuple(boxes.shape)}")
        labels = labels.reshape(-1).to(torch.int64)
        if labels.shape[0] != boxes.shape[0]:
            raise TargetError(f"target {i}: {boxes.shape[0]} boxes but {labels.shape[0]} labels")
        if labels.numel() and (int(labels.min()) < 0 or int(labels.max()) >= num_classes):
            raise TargetError(
                f"target {i}: labels must be in [0, {num_classes}), got "
                f"[{int(labels.min())}, {int(labels.max())}]"
            )
        if not torch.isfinite(boxes).all():
            raise TargetError(f"target {i}: boxes contain NaN or inf")
        if boxes.numel() and (float(boxes.min()) < 0.0 or float(boxes.max()) > 1.0):
            raise TargetError(
                f"target {i}: boxes must be normalized cxcywh in [0, 1], got values in "
                f"[{float(boxes.min()):.3g}, {float(boxes.max()):.3g}]"
            )
        out.append(DetectionTarget(boxes=boxes, labels=labels))
    return out
