"""Detector presets as data: one TOML file per detector, one table per preset (``tiny``, ``kitti``).

Read with :func:`cod_core.presets.load_presets`: a table may extend another with
``base = "<preset>"`` and hold only what differs.
"""

from __future__ import annotations

from functools import cache
from importlib.resources import files
from types import MappingProxyType
from typing import Any

from cod_core.presets import load_presets as load_preset_file

__all__ = ["load_presets"]


@cache
def load_presets(detector: str) -> MappingProxyType[str, dict[str, Any]]:
    """The resolved presets of ``detector`` from ``cod_detectors/presets/<detector>.toml``."""
    resource = files(__package__).joinpath(f"{detector}.toml")
    presets = load_preset_file(resource, label=f"cod_detectors/presets/{detector}.toml")
    return MappingProxyType(presets)
