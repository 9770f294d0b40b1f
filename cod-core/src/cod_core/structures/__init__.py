"""Data types passed between datasets, detectors, the image branch and evaluation (DESIGN.md)."""

from cod_core.geometry.calibration import Calibration
from cod_core.structures.annotations import IGNORE_LABEL, Annotations
from cod_core.structures.batch import Batch, collate
from cod_core.structures.detections import ConsistentDetections, Detections2D, Detections3D
from cod_core.structures.frame import Frame

__all__ = [
    "IGNORE_LABEL",
    "Annotations",
    "Batch",
    "Calibration",
    "ConsistentDetections",
    "Detections2D",
    "Detections3D",
    "Frame",
    "collate",
]
