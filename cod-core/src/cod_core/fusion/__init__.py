"""COD's LiDAR-query fusion: 3D detections become queries of RT-DETR's decoder, so the 2D
box from query ``i`` belongs to 3D box ``i`` by construction (DESIGN.md, "Fusion").

Entry points:

- :func:`build_consistency_detector` ``(*, detector, preset="tiny", class_names, **overrides)``
  ``-> ConsistencyDetector``; ``forward(batch) -> ConsistencyOutput(losses, detections, ...)``.
- :func:`build_image_detector` ``(*, preset="tiny", class_names, **overrides) -> ImageDetector``.
- :mod:`cod_core.fusion.baselines`: ``projection`` and ``matching``.
- :class:`FusionConfig`: every fusion option with its default.

One role per file: ``config`` (options), ``reference`` (reference boxes), ``content`` (query
content), ``queries`` (query sets, inference selection), ``assignment`` (training queries),
``losses`` (the joint loss), ``scoring`` (final score), ``inference`` (outputs →
ConsistentDetections), ``model`` (composition), ``image_detector``, ``builder``, ``baselines``.
"""

from cod_core.fusion.builder import (
    build_consistency_detector,
    build_image_detector,
    consistency_detector_from_config,
    list_presets,
)
from cod_core.fusion.config import FusionConfig, FusionConfigError
from cod_core.fusion.image_detector import ImageDetector, ImageDetectorOutput
from cod_core.fusion.model import ConsistencyDetector, ConsistencyOutput
from cod_core.fusion.queries import LidarQueries, SampleQueries

__all__ = [
    "ConsistencyDetector",
    "ConsistencyOutput",
    "FusionConfig",
    "FusionConfigError",
    "ImageDetector",
    "ImageDetectorOutput",
    "LidarQueries",
    "SampleQueries",
    "build_consistency_detector",
    "build_image_detector",
    "consistency_detector_from_config",
    "list_presets",
]
