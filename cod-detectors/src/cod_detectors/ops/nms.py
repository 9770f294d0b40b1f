"""Re-exports of the rotated NMS that lives in :mod:`cod_core.geometry.nms`, kept so that
``cod_detectors.ops.nms`` imports work."""

from __future__ import annotations

from cod_core.geometry.nms import multiclass_nms, rotated_nms

__all__ = ["multiclass_nms", "rotated_nms"]
