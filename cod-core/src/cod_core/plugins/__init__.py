"""The ``cod`` plugin system (pluggy, entry-point group ``cod``).

Hooks are specified in :mod:`cod_core.plugins.hookspecs`; see its docstring for how to write a
plugin. The built-in detectors and datasets register through the same entry points.
"""

from cod_core.plugins.manager import (
    ENTRY_POINT_GROUP,
    PluginInfo,
    PluginRegistry,
    get_dataset,
    get_detector,
    hookimpl,
    list_datasets,
    list_detectors,
    registered,
    registry,
)
from cod_core.plugins.specs import DatasetSpec, DetectorSpec

__all__ = [
    "ENTRY_POINT_GROUP",
    "DatasetSpec",
    "DetectorSpec",
    "PluginInfo",
    "PluginRegistry",
    "get_dataset",
    "get_detector",
    "hookimpl",
    "list_datasets",
    "list_detectors",
    "registered",
    "registry",
]
