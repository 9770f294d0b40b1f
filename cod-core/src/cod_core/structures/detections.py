"""Detections: 3D from a LiDAR detector, 2D from the image branch, and consistent pairs."""

from __future__ import annotations

from dataclasses import dataclass, field

import torch


def _check(name: str, tensor: torch.Tensor, shape: tuple[int | None, ...]) -> None:
    if tensor.dim() != len(shape) or any(
        s is not None and t != s for t, s in zip(tensor.shape, shape)
    ):
        raise ValueError(f"{name} must have shape {shape} (None = any), got {tuple(tensor.shape)}")


@dataclass(kw_only=True, eq=False)
class Detections3D:
    """One sample's 3D detections, decoded and after NMS, in the LiDAR frame, detached.

    Attributes:
        boxes: (K, 7) ``(x, y, z, dx, dy, dz, yaw)``.
        scores: (K,) confidence in [0, 1].
        labels: (K,) int64 class indices.
    """

    boxes: torch.Tensor
    scores: torch.Tensor
    labels: torch.Tensor

    def __post_init__(self) -> None:
        _check("Detections3D.boxes", self.boxes, (None, 7))
        k = self.boxes.shape[0]
        _check("Detections3D.scores", self.scores, (k,))
        _check("Detections3D.labels", self.labels, (k,))

    @classmethod
    def empty(cls, device: torch.device | str | None = None) -> Detections3D:
        return cls(
            boxes=torch.zeros((0, 7), device=device),
            scores=torch.zeros((0,), device=device),
            labels=torch.zeros((0,), dtype=torch.int64, device=device),
        )

    def __len__(self) -> int:
        return int(self.boxes.shape[0])

    def to(self, device: torch.device | str) -> Detections3D:
        return Detections3D(
            boxes=self.boxes.to(device),
            scores=self.scores.to(device),
            labels=self.labels.to(device),
        )


@dataclass(kw_only=True, eq=False)
class Detections2D:
    """One sample's image-only detections.

    Attributes:
        boxes: (K, 4) ``(x1, y1, x2, y2)`` in original image pixels.
        scores: (K,).
        labels: (K,) int64.
    """

    boxes: torch.Tensor
    scores: torch.Tensor
    labels: torch.Tensor

    def __post_init__(self) -> None:
        _check("Detections2D.boxes", self.boxes, (None, 4))
        k = self.boxes.shape[0]
        _check("Detections2D.scores", self.scores, (k,))
        _check("Detections2D.labels", self.labels, (k,))

    @classmethod
    def empty(cls, device: torch.device | str | None = None) -> Detections2D:
        return cls(
            boxes=torch.zeros((0, 4), device=device),
            scores=torch.zeros((0,), device=device),
            labels=torch.zeros((0,), dtype=torch.int64, device=device),
        )

    def __len__(self) -> int:
        return int(self.boxes.shape[0])


@dataclass(kw_only=True, eq=False)
class ConsistentDetections:
    """One sample's consistent detections: row ``i`` of ``boxes3d`` and ``boxes2d`` is one object.

    Attributes:
        boxes3d: (K, 7) LiDAR frame.
        boxes2d: (K, 4) original image pixels.
        scores: (K,).
        labels: (K,) int64.
        ids: (K,) int64 object ids, unique within the sample.
        image_only: detections of the image branch that no LiDAR query explains.
    """

    boxes3d: torch.Tensor
    boxes2d: torch.Tensor
    scores: torch.Tensor
    labels: torch.Tensor
    ids: torch.Tensor
    image_only: Detections2D = field(default_factory=Detections2D.empty)

    def __post_init__(self) -> None:
        _check("ConsistentDetections.boxes3d", self.boxes3d, (None, 7))
        k = self.boxes3d.shape[0]
        _check("ConsistentDetections.boxes2d", self.boxes2d, (k, 4))
        for name in ("scores", "labels", "ids"):
            _check(f"ConsistentDetections.{name}", getattr(self, name), (k,))
        if k and torch.unique(self.ids).numel() != k:
            raise ValueError("ConsistentDetections.ids must be unique within a sample")

    def __len__(self) -> int:
        return int(self.boxes3d.shape[0])
