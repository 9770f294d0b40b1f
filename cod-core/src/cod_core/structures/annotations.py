"""Ground-truth annotations of one frame."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np
import torch

ArrayLike = np.ndarray | torch.Tensor

#: Label index of an object kept for evaluation (a neighbour class such as Van or Person_sitting,
#: or any name outside the class list) but not a training target.
IGNORE_LABEL = -1


@dataclass(kw_only=True, eq=False)
class Annotations:
    """The labelled objects of one frame (numpy arrays, or torch tensors after :meth:`to_tensors`).

    Attributes:
        boxes3d: (M, 7) ``(x, y, z, dx, dy, dz, yaw)`` in the LiDAR frame.
        boxes2d: (M, 4) ``(x1, y1, x2, y2)`` in original image pixels.
        labels: (M,) int64 indices into ``class_names``; :data:`IGNORE_LABEL` for objects kept only
            for evaluation.
        names: the M object type names as written in the source (``Car``, ``Van``, ...).
        truncation: (M,) float in [0, 1].
        occlusion: (M,) int, KITTI levels 0 (visible) to 3 (unknown).
        alpha: (M,) KITTI observation angle (radians).
        dontcare_boxes2d: (D, 4) image regions marked DontCare.
        class_names: the class list that ``labels`` index.
    """

    boxes3d: ArrayLike
    boxes2d: ArrayLike
    labels: ArrayLike
    names: list[str]
    truncation: ArrayLike
    occlusion: ArrayLike
    alpha: ArrayLike
    dontcare_boxes2d: ArrayLike
    class_names: tuple[str, ...] = field(default=("Car", "Pedestrian", "Cyclist"))

    _PER_OBJECT = ("boxes3d", "boxes2d", "labels", "truncation", "occlusion", "alpha")

    def __post_init__(self) -> None:
        m = len(self.names)
        expected = {"boxes3d": 7, "boxes2d": 4}
        for name in self._PER_OBJECT:
            value = getattr(self, name)
            if value.shape[0] != m:
                raise ValueError(f"Annotations.{name} has {value.shape[0]} rows for {m} objects")
            if name in expected and tuple(value.shape[1:]) != (expected[name],):
                raise ValueError(
                    f"Annotations.{name} must be (M, {expected[name]}), got {tuple(value.shape)}"
                )
        if tuple(self.dontcare_boxes2d.shape[1:]) != (4,):
            raise ValueError(
                f"Annotations.dontcare_boxes2d must be (D, 4), got {tuple(self.dontcare_boxes2d.shape)}"
            )
        self.class_names = tuple(self.class_names)

    @classmethod
    def empty(cls, class_names: Sequence[str] = ("Car", "Pedestrian", "Cyclist")) -> Annotations:
        """A frame with no labelled objects."""
        return cls(
            boxes3d=np.zeros((0, 7), np.float32),
            boxes2d=np.zeros((0, 4), np.float32),
            labels=np.zeros((0,), np.int64),
            names=[],
            truncation=np.zeros((0,), np.float32),
            occlusion=np.zeros((0,), np.int64),
            alpha=np.zeros((0,), np.float32),
            dontcare_boxes2d=np.zeros((0, 4), np.float32),
            class_names=tuple(class_names),
        )

    def __len__(self) -> int:
        return len(self.names)

    def select(self, mask: Any) -> Annotations:
        """The objects where ``mask`` (M,) bool or an index array selects; DontCare regions kept."""
        if isinstance(self.labels, torch.Tensor):
            index = torch.as_tensor(mask, device=self.labels.device)
            if index.dtype == torch.bool:
                index = index.nonzero().flatten()
            idx_list = index.tolist()
        else:
            index = np.asarray(mask)
            if index.dtype == bool:
                index = np.flatnonzero(index)
            idx_list = index.tolist()
        kwargs = {name: getattr(self, name)[index] for name in self._PER_OBJECT}
        return replace(self, **kwargs, names=[self.names[i] for i in idx_list])

    @property
    def trainable(self) -> Annotations:
        """Only the objects whose label is a training class (label ≥ 0)."""
        return self.select(self.labels >= 0)

    def to_tensors(self, device: torch.device | str | None = None) -> Annotations:
        """The same annotations as torch tensors (float32 boxes and angles, int64 labels)."""
        out: dict[str, Any] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, np.ndarray | torch.Tensor):
                tensor = torch.as_tensor(
                    np.asarray(value) if isinstance(value, np.ndarray) else value
                )
                dtype = torch.int64 if f.name in ("labels", "occlusion") else torch.float32
                out[f.name] = tensor.to(device=device, dtype=dtype)
        return replace(self, **out)

    def to_numpy(self) -> Annotations:
        """The same annotations as numpy arrays."""
        out: dict[str, Any] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, torch.Tensor):
                out[f.name] = value.detach().cpu().numpy()
        return replace(self, **out)
