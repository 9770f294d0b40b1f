"""The built-in detectors' plugin, registered through the ``cod`` entry point like any third party."""

from __future__ import annotations

from collections.abc import Callable
from importlib import import_module

from cod_core.plugins.specs import DetectorSpec

#: Model modules; each defines ``detector_spec() -> DetectorSpec``.
DETECTOR_MODULES = (
    "cod_detectors.models.pointpillars",
    "cod_detectors.models.second",
    "cod_detectors.models.pillarnet",
    "cod_detectors.models.centerpoint",
)


def cod_register_detectors(register: Callable[[DetectorSpec], None]) -> None:
    """Register PointPillars, SECOND, PillarNet and CenterPoint."""
    for module in DETECTOR_MODULES:
        register(import_module(module).detector_spec())
