"""Test plugin: the built-in detectors, except that on rank 1 of a distributed run every
training batch loses all its points (a rank whose whole batch has no point in range).

``empty-rank-NAME`` builds the ``tiny`` preset of the built-in ``NAME`` and empties
``batch.points`` before its forward when ``RANK`` is 1 and the model is in training mode.
``empty-rank-skipping`` is a third-party-style detector that skips a layer when its batch has
no points, so that rank 1 leaves that layer's parameters without a gradient.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any

import torch
from torch import nn

from cod_core.detector import Detector3DOutput
from cod_core.plugins import list_detectors
from cod_core.structures import Batch, Detections3D

PREFIX = "empty-rank-"
BUILTIN = ("pointpillars", "second", "pillarnet", "centerpoint")


def _emptied_on_rank_1(model: Any) -> Any:
    base = type(model)

    def forward(self: Any, batch: Batch) -> Any:
        if self.training and os.environ.get("RANK") == "1":
            batch.points = [p[:0] for p in batch.points]
        return base.forward(self, batch)

    model.__class__ = type(f"EmptyRank{base.__name__}", (base,), {"forward": forward})
    return model


class SkippingDetector(nn.Module):
    """One box per sample from a learned constant, plus a point layer that runs only when the
    batch has points (the pattern that leaves parameters unused on an empty rank)."""

    def __init__(self, *, class_names: Any) -> None:
        super().__init__()
        self.class_names = tuple(class_names)
        self.input_size = None
        self.box = nn.Parameter(torch.tensor([10.0, 0.0, -1.0, 4.0, 1.6, 1.5, 0.0]))
        self.point_layer = nn.Linear(4, 7)

    def forward(self, batch: Batch) -> Detector3DOutput:
        if self.training and os.environ.get("RANK") == "1":
            batch.points = [p[:0] for p in batch.points]
        boxes = self.box.expand(len(batch), 7)
        points = torch.cat(batch.points)
        if points.shape[0] > 0:
            boxes = boxes + 0.01 * self.point_layer(points[:, :4]).mean(dim=0)
        losses = {}
        if batch.targets is not None:
            first = [t.boxes3d[0] if len(t) else boxes.new_zeros(7) for t in batch.targets]
            losses["loss_box"] = nn.functional.smooth_l1_loss(boxes, torch.stack(first))
        detections = [Detections3D(boxes=b[None].detach(), scores=torch.full((1,), 0.5),
                                   labels=torch.zeros(1, dtype=torch.int64)) for b in boxes]  # fmt: skip
        return Detector3DOutput(losses=losses, detections=detections)


def cod_register_detectors(register: Callable[[Any], None]) -> None:
    from cod_core.plugins.specs import DetectorSpec

    specs = {spec.name: spec for spec in list_detectors()}
    for name in BUILTIN:
        spec = specs[name]
        register(
            DetectorSpec(
                name=PREFIX + name,
                description=f"{name} whose rank-1 training batches have no points (a test)",
                presets={"tiny": {}},
                build=lambda preset, class_names, spec=spec, **kw: _emptied_on_rank_1(
                    spec.create("tiny", class_names)
                ),
            )
        )
    register(
        DetectorSpec(
            name=PREFIX + "skipping",
            description="skips its point layer without points; empty on rank 1 (a test)",
            presets={"tiny": {}},
            build=lambda preset, class_names, **kw: SkippingDetector(class_names=class_names),
        )
    )
