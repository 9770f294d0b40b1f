"""RT-DETR, the image branch of COD (pure torch, no torchvision).

Entry points:

- :func:`build_rtdetr` ``(variant="r18", num_classes=80, **overrides) -> RTDETR``
- :func:`build_criterion` / :func:`build_postprocessor` (same presets)
- :class:`ExtraQueries` — the hook through which COD feeds LiDAR queries to the decoder.

See :class:`RTDETR` for the input/output contract (images ``(B, 3, H, W)`` in ``[0, 1]``,
targets with normalized cxcywh ``boxes`` and ``labels``).
"""

from .build import (
    PresetError,
    build_criterion,
    build_postprocessor,
    build_rtdetr,
    list_variants,
    resolve_config,
)
from .criterion import RTDETRCriterion
from .matcher import HungarianMatcher, MatchIndices
from .model import RTDETR, RTDETRInputError
from .outputs import DenoisingMeta, ExtraQueries, ExtraQueryError, QueryGroupOutput, RTDETROutput
from .postprocessor import Detections2D, RTDETRPostProcessor
from .targets import DetectionTarget, TargetError, as_detection_targets

__all__ = [
    "RTDETR",
    "DenoisingMeta",
    "DetectionTarget",
    "Detections2D",
    "ExtraQueries",
    "ExtraQueryError",
    "HungarianMatcher",
    "MatchIndices",
    "PresetError",
    "QueryGroupOutput",
    "RTDETRCriterion",
    "RTDETRInputError",
    "RTDETROutput",
    "RTDETRPostProcessor",
    "TargetError",
    "as_detection_targets",
    "build_criterion",
    "build_postprocessor",
    "build_rtdetr",
    "list_variants",
    "resolve_config",
]
