"""The consistency detector: a 3D detector whose boxes are queries of RT-DETR's decoder.

Composition only: the 3D detector (any registered :class:`~cod_core.detector.Detector3D`),
the image branch (:class:`~cod_core.rtdetr.RTDETR`), the query content module, and the
functions of this package that choose the queries, compute the loss and read the outputs.
RT-DETR and the 3D detector stay unaware of each other.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

from torch import Tensor, nn

from cod_core.fusion.assignment import training_queries
from cod_core.fusion.config import FusionConfig
from cod_core.fusion.content import QueryContent
from cod_core.fusion.inference import consistent_detections, empty_consistent
from cod_core.fusion.losses import image_losses, joint_losses
from cod_core.fusion.queries import LidarQueries, inference_queries
from cod_core.rtdetr import RTDETR, ExtraQueries, RTDETRCriterion, RTDETROutput
from cod_core.rtdetr.batch_adapter import rtdetr_targets
from cod_core.rtdetr.postprocessor import RTDETRPostProcessor
from cod_core.structures import Batch, ConsistentDetections, Detections3D

__all__ = ["ConsistencyDetector", "ConsistencyOutput"]


@dataclass(kw_only=True, eq=False)
class ConsistencyOutput:
    """What :meth:`ConsistencyDetector.forward` returns.

    Attributes:
        losses: ``lidar/<key>`` (the detector's) and ``image/<key>`` (RT-DETR's, × α) scalar
            tensors, when training on a batch with targets; the training loss is their sum.
        detections: one :class:`ConsistentDetections` per sample (row ``k`` = query
            ``ids[k]``: its 3D box and the 2D box regressed from it), original pixels.
        detections3d: the detector's own detections (the LiDAR-only result).
        queries: the LiDAR queries that were fed to the decoder (None without images).
        image: RT-DETR's raw outputs (None without images).
    """

    losses: dict[str, Tensor] = field(default_factory=dict)
    detections: list[ConsistentDetections] = field(default_factory=list)
    detections3d: list[Detections3D] = field(default_factory=list)
    queries: LidarQueries | None = None
    image: RTDETROutput | None = None


class ConsistencyDetector(nn.Module):
    """COD: one forward gives every object a 3D box and a 2D box with the same id.

    ``forward(batch) -> ConsistencyOutput``. In training with targets the queries are the
    detections matched to the ground truth (:mod:`~cod_core.fusion.assignment`); otherwise
    every detection above the threshold (targets are never read). A batch without images
    (LiDAR-only frames) gives the detector's losses and empty consistent detections.

    Args:
        detector3d: the LiDAR detector; its ``class_names`` are the model's.
        image_head: RT-DETR with ``num_classes == len(class_names)``.
        criterion, postprocessor: RT-DETR's loss and top-k post-processor.
        fusion: the fusion options.
        name, preset: for logs and result metadata (``"cod:<detector>"``, the preset name).
        config: the resolved build configuration (JSON-serializable).
    """

    def __init__(
        self,
        *,
        detector3d: nn.Module,
        image_head: RTDETR,
        criterion: RTDETRCriterion,
        postprocessor: RTDETRPostProcessor,
        fusion: FusionConfig,
        name: str = "cod",
        preset: str = "custom",
        config: dict[str, Any] | None = None,
    ) -> None:
        super().__init__()
        class_names = tuple(detector3d.class_names)
        if image_head.num_classes != len(class_names):
            raise ValueError(
                f"RT-DETR has {image_head.num_classes} classes, the 3D detector {len(class_names)}"
            )
        self.detector3d = detector3d
        self.image_head = image_head
        self.query_content = QueryContent(
            num_classes=len(class_names),
            hidden_dim=image_head.hidden_dim,
            score_box=fusion.content_score_box,
            memory=fusion.content_memory,
            memory_points=fusion.memory_points,
        )
        self.criterion = criterion
        self.postprocessor = postprocessor
        self.fusion = fusion
        self.class_names = class_names
        self.name = name
        self.preset = preset
        self.config: dict[str, Any] = dict(config or {"fusion": fusion.to_dict()})

    def gradient_branches(self) -> dict[str, list[nn.Parameter]]:
        """The parameters of the 3D detector (``lidar``) and of everything else (``image``: the
        image head and the query content): the engine clips each branch's gradient norm on its
        own, as if it were trained alone (:func:`cod_core.engine.optim.clip_gradients`)."""
        lidar = list(self.detector3d.parameters())
        ids = {id(p) for p in lidar}
        return {"lidar": lidar, "image": [p for p in self.parameters() if id(p) not in ids]}

    @property
    def input_size(self) -> tuple[int, int]:
        """``(H, W)`` the images should be collated to."""
        return self.image_head.input_size

    def forward(self, batch: Batch) -> ConsistencyOutput:
        # the LiDAR detections are the queries: always decoded, whatever the caller reads
        lidar = self.detector3d(
            batch if batch.needs_detections else replace(batch, needs_detections=True)
        )
        detections3d = list(lidar.detections)
        if batch.images is None:
            return ConsistencyOutput(
                losses=joint_losses(lidar.losses, {}, alpha=self.fusion.alpha),
                detections=[empty_consistent(batch.device) for _ in range(len(batch))],
                detections3d=detections3d,
            )
        feats = self.image_head.encode(batch.images)
        supervised = self.training and batch.targets is not None
        targets = rtdetr_targets(batch) if supervised else None
        if supervised:
            queries = training_queries(
                detections3d, batch, targets, class_names=self.class_names, config=self.fusion
            )
        else:
            queries = inference_queries(detections3d, batch, self.fusion)
        content = self.query_content(
            queries.labels, queries.scores, queries.boxes3d, queries.reference, feats
        )
        extra = ExtraQueries(
            boxes=queries.reference,
            content=content,
            valid=queries.valid,
            policy=self.fusion.attention,
        )
        size = (int(batch.images.shape[-2]), int(batch.images.shape[-1]))
        outputs = self.image_head.decode(feats, targets, extra, image_size=size)
        image = {}
        if supervised:
            image = image_losses(
                self.criterion, outputs, targets, queries, topk_matching=self.fusion.topk_matching
            )
        if self.training and not batch.needs_detections:  # a training step reads the losses only
            detections = [empty_consistent(batch.device) for _ in range(len(batch))]
        else:
            detections = consistent_detections(
                batch, queries, outputs, self.postprocessor, self.fusion
            )
        return ConsistencyOutput(
            losses=joint_losses(lidar.losses, image, alpha=self.fusion.alpha),
            detections=detections,
            detections3d=detections3d,
            queries=queries,
            image=outputs,
        )
