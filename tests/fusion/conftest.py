"""Shared helpers of the fusion tests: a detector that returns fixed boxes, toy batches."""

from __future__ import annotations

from collections.abc import Sequence

import pytest
import torch
from torch import nn

from cod_core.detector import Detector3DOutput
from cod_core.fusion import ConsistencyDetector, FusionConfig
from cod_core.rtdetr import build_criterion, build_postprocessor, build_rtdetr
from cod_core.structures import Batch, Detections3D, collate
from cod_core.testing import toy_frames

CLASSES = ("Car", "Pedestrian", "Cyclist")
INPUT_SIZE = (128, 384)


class FixedDetector(nn.Module):
    """A Detector3D whose detections are set by the test (``self.detections``), with one
    learnable scalar so a loss can reach it."""

    def __init__(self, class_names: Sequence[str] = CLASSES) -> None:
        super().__init__()
        self.class_names = tuple(class_names)
        self.weight = nn.Parameter(torch.ones(()))
        self.detections: list[Detections3D] = []

    def forward(self, batch: Batch) -> Detector3DOutput:
        losses = {"loss_fixed": (self.weight - 2.0) ** 2} if batch.targets is not None else {}
        dets = self.detections or [Detections3D.empty() for _ in range(len(batch))]
        return Detector3DOutput(losses=losses, detections=list(dets))


def fixed_cod(**fusion: object) -> tuple[ConsistencyDetector, FixedDetector]:
    """A tiny COD around a :class:`FixedDetector` (seeded weights)."""
    torch.manual_seed(0)
    detector = FixedDetector()
    model = ConsistencyDetector(
        detector3d=detector,
        image_head=build_rtdetr("tiny", num_classes=len(CLASSES)),
        criterion=build_criterion("tiny", num_classes=len(CLASSES)),
        postprocessor=build_postprocessor("tiny"),
        fusion=FusionConfig(**fusion),
        name="cod:fixed",
        preset="tiny",
    )
    return model, detector


def gt_detections(batch: Batch, *, score: float = 0.9) -> list[Detections3D]:
    """The batch's trainable ground-truth 3D boxes as detections."""
    out = []
    for ann in batch.targets:
        keep = ann.labels >= 0
        n = int(keep.sum())
        out.append(
            Detections3D(
                boxes=ann.boxes3d[keep].clone(),
                scores=torch.full((n,), score) - 0.01 * torch.arange(n),
                labels=ann.labels[keep].clone(),
            )
        )
    return out


@pytest.fixture
def toy_batch() -> Batch:
    """Two toy frames with images, 3-4 objects each."""
    return collate(toy_frames(2, seed=5, with_images=True, objects_per_frame=(3, 4)), INPUT_SIZE)
