"""A tiny stand-in 3D detector for the distributed test: its loss is a plain mean over the
samples and it has no BatchNorm, so one process on a batch of 2B frames and two processes on B
frames each must take the same step (DDP averages the gradients)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from cod_core.detector import Detector3DOutput
from cod_core.structures import Batch, Detections3D

NAME = "engine-standin"


class StandInDetector(nn.Module):
    """One box per sample, regressed from the mean point (x, y, z, intensity)."""

    def __init__(self, *, class_names: Sequence[str]) -> None:
        super().__init__()
        self.class_names = tuple(class_names)
        self.input_size = None
        self.net = nn.Sequential(nn.Linear(4, 32), nn.ReLU(), nn.Linear(32, 7))

    def forward(self, batch: Batch) -> Detector3DOutput:
        features = torch.stack([p[:, :4].mean(dim=0) for p in batch.points])
        raw = self.net(features)
        boxes = torch.cat([raw[:, :3], F.softplus(raw[:, 3:6]) + 0.1, raw[:, 6:]], dim=1)
        losses = {}
        if batch.targets is not None:
            first = [t.boxes3d[:1].mean(dim=0) if len(t) else boxes.new_zeros(7)
                     for t in batch.targets]  # fmt: skip
            losses["loss_box"] = F.smooth_l1_loss(boxes, torch.stack(first).to(boxes))
        detections = [
            Detections3D(
                boxes=boxes[i : i + 1].detach(),
                scores=torch.full((1,), 0.5),
                labels=torch.zeros(1, dtype=torch.int64),
            )
            for i in range(len(batch))
        ]
        return Detector3DOutput(losses=losses, detections=detections)


def cod_register_detectors(register: Callable[[Any], None]) -> None:
    from cod_core.plugins.specs import DetectorSpec

    register(
        DetectorSpec(
            name=NAME,
            description="stand-in for the engine's distributed test",
            presets={"tiny": {}},
            build=lambda preset, class_names, **kw: StandInDetector(class_names=class_names),
        )
    )
