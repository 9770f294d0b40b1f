"""Detector presets as data: one TOML file per detector, one table per preset (``tiny``, ``kitti``)."""

from __future__ import annotations

import tomllib
from functools import cache
from importlib.resources import files
from types import MappingProxyType
from typing import Any


@cache
def load_presets(detector: str) -> MappingProxyType[str, dict[str, Any]]:
    """The presets of ``detector`` read from ``cod_detectors/presets/<detector>.toml``."""
    text = files(__package__).joinpath(f"{detector}.toml").read_text(encoding="utf-8")
    return MappingProxyType(tomllib.loads(text))
