"""The options a detector is built from: a named preset table with the caller's overrides.

Every detector's ``build(preset, class_names, **overrides)`` starts here: the table ``preset``
of ``cod_detectors/presets/<name>.toml`` (inheritance resolved) with ``overrides`` merged in,
nested tables key by key, strictly (:func:`cod_core.presets.resolve_preset`: an unknown preset
is an :class:`~cod_core.presets.UnknownPresetError`, also a ``KeyError``; an unknown option a
:class:`~cod_core.presets.PresetError`, also a ``ValueError``).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

from cod_core.presets import resolve_preset
from cod_detectors.presets import load_presets

__all__ = ["ANCHOR_TABLES", "preset_config"]

#: the anchor heads' per-class anchor tables take any class name
ANCHOR_TABLES = ("head.anchors",)


def preset_config(
    name: str, preset: str, overrides: Mapping[str, Any], *, open_tables: Iterable[str] = ()
) -> dict[str, Any]:
    """Preset ``preset`` of detector ``name`` merged with ``overrides`` (strict)."""
    return resolve_preset(
        load_presets(name), preset, overrides, label=name, open_tables=open_tables
    )
