"""The Detector3D protocol: what every LiDAR detector (built-in or plugin) provides."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import torch

from cod_core.structures.batch import Batch
from cod_core.structures.detections import Detections3D


@dataclass(kw_only=True, eq=False)
class Detector3DOutput:
    """What ``Detector3D.forward`` returns.

    Attributes:
        losses: named scalar loss tensors when the batch carries targets (and the model is
            learned), else empty. The training engine sums them.
        detections: one :class:`Detections3D` per sample, decoded and after NMS, in the LiDAR frame,
            detached — produced in training too, since they are the image decoder's queries.
    """

    losses: dict[str, torch.Tensor] = field(default_factory=dict)
    detections: list[Detections3D] = field(default_factory=list)


@runtime_checkable
class Detector3D(Protocol):
    """A 3D detector: an ``nn.Module`` with ``class_names`` and ``forward(batch) -> Detector3DOutput``.

    The detector reads ``batch.points`` (list of (N_i, 4) LiDAR-frame tensors) and, for losses,
    ``batch.targets`` (``boxes3d`` (M, 7) LiDAR frame and ``labels`` (M,), label -1 = ignore).
    ``class_names[i]`` names label ``i`` of its detections. Under autocast (mixed-precision
    training) its losses and detections stay float32: cast the head's outputs and compute
    losses and boxes inside :func:`cod_core.mixed_precision.float32_region` (the conformance
    test checks it for every registered detector).
    """

    class_names: tuple[str, ...]

    def forward(self, batch: Batch) -> Detector3DOutput: ...

    def __call__(self, batch: Batch) -> Detector3DOutput: ...
