"""The bare image branch on a COD :class:`~cod_core.structures.Batch` (the ``matching``
baseline's RT-DETR, and ``model.kind = "image"`` runs)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from torch import Tensor, nn

from cod_core.rtdetr import RTDETR, RTDETRCriterion
from cod_core.rtdetr.batch_adapter import detections_to_original_pixels, rtdetr_targets
from cod_core.rtdetr.postprocessor import RTDETRPostProcessor
from cod_core.structures import Batch, Detections2D

__all__ = ["ImageDetector", "ImageDetectorOutput"]


@dataclass(kw_only=True, eq=False)
class ImageDetectorOutput:
    """``losses`` (RT-DETR's, training with targets only) and one :class:`Detections2D` per
    sample in original pixels (top-k by score, no NMS)."""

    losses: dict[str, Tensor] = field(default_factory=dict)
    detections: list[Detections2D] = field(default_factory=list)


class ImageDetector(nn.Module):
    """RT-DETR reading ``batch.images`` and, for the loss, the targets' 2D boxes.

    ``forward(batch) -> ImageDetectorOutput``. Attributes as for the consistency detector:
    ``class_names``, ``input_size``, ``name`` (``"rtdetr"``), ``preset``, ``config``.
    """

    def __init__(
        self,
        *,
        model: RTDETR,
        criterion: RTDETRCriterion,
        postprocessor: RTDETRPostProcessor,
        class_names: tuple[str, ...],
        preset: str = "custom",
        config: dict[str, Any] | None = None,
    ) -> None:
        super().__init__()
        if model.num_classes != len(class_names):
            raise ValueError(
                f"RT-DETR has {model.num_classes} classes for {len(class_names)} class names"
            )
        self.model = model
        self.criterion = criterion
        self.postprocessor = postprocessor
        self.class_names = tuple(class_names)
        self.name = "rtdetr"
        self.preset = preset
        self.config: dict[str, Any] = dict(config or {})

    @property
    def input_size(self) -> tuple[int, int]:
        return self.model.input_size

    def forward(self, batch: Batch) -> ImageDetectorOutput:
        if batch.images is None:
            raise ValueError(
                f"the image detector needs images; frames {', '.join(batch.frame_ids[:3])} "
                "have none (LiDAR-only)"
            )
        supervised = self.training and batch.targets is not None
        targets = rtdetr_targets(batch) if supervised else None
        outputs = self.model(batch.images, targets)
        losses = self.criterion(outputs, targets) if supervised else {}
        if self.training and not batch.needs_detections:
            device = batch.images.device
            return ImageDetectorOutput(
                losses=losses, detections=[Detections2D.empty(device) for _ in range(len(batch))]
            )
        detections = detections_to_original_pixels(batch, self.postprocessor(outputs))
        return ImageDetectorOutput(losses=losses, detections=detections)
