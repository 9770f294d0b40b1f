"""The options a detector is built from: a named preset table with the caller's overrides.

Every detector's ``build(preset, class_names, **overrides)`` starts here: the table ``preset``
of ``cod_detectors/presets/<name>.toml`` (an unknown name is a ``KeyError`` listing the
presets) with ``overrides`` merged in, nested tables key by key.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from typing import Any

from cod_detectors.presets import load_presets

__all__ = ["merge_preset", "preset_config"]


def merge_preset(preset: Mapping[str, Any], overrides: Mapping[str, Any]) -> dict[str, Any]:
    """A deep copy of ``preset`` with ``overrides`` merged in (nested tables merged key by key)."""
    out = copy.deepcopy(dict(preset))
    for key, value in overrides.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = merge_preset(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def preset_config(name: str, preset: str, overrides: Mapping[str, Any]) -> dict[str, Any]:
    """Preset ``preset`` of detector ``name`` merged with ``overrides``."""
    presets = load_presets(name)
    if preset not in presets:
        raise KeyError(f"{name} has no preset {preset!r}; presets: {', '.join(sorted(presets))}")
    return merge_preset(presets[preset], overrides)
