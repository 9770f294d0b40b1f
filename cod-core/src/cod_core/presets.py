"""Presets as data: one TOML file per model family, one table per preset, with inheritance.

Every preset of COD (the detectors' ``cod_detectors/presets/*.toml``, RT-DETR's
``cod_core/rtdetr/presets.toml``) is read and resolved here:

- :func:`load_presets` parses the TOML and resolves inheritance: a preset table may say
  ``base = "kitti"`` and then holds only what differs; nested tables merge key by key
  (like RT-DETR's ``__include__`` or OpenPCDet's ``_BASE_CONFIG_``), lists and scalars replace.
- :func:`resolve_preset` merges a caller's overrides into one preset, strictly: an option is
  known when some preset of the family sets it (at the same place in the nesting); anything
  else is a :class:`PresetError` naming the option and the ones that exist.
- :func:`record_preset` stamps a built model with ``name``, ``preset`` and the resolved
  ``config`` it was built from.

Errors are one line and name the source (the file, or ``label``).
"""

from __future__ import annotations

import copy
import os
import tomllib
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, Protocol

__all__ = [
    "BASE_KEY",
    "PresetError",
    "UnknownPresetError",
    "load_presets",
    "merge_tables",
    "record_preset",
    "resolve_preset",
]

#: the key of a preset table that names the preset it extends
BASE_KEY = "base"


class PresetError(ValueError):
    """A preset file, preset name or override that is not valid (the message is one line)."""


class UnknownPresetError(PresetError, KeyError):
    """A preset name the family does not define (also a ``KeyError``, as a missing name is)."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


class _Readable(Protocol):
    def read_text(self, encoding: str = ...) -> str: ...


def merge_tables(base: Mapping[str, Any], update: Mapping[str, Any]) -> dict[str, Any]:
    """A deep copy of ``base`` with ``update`` merged in: tables key by key, other values replaced."""
    out = copy.deepcopy(dict(base))
    for key, value in update.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = merge_tables(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def _read(source: str | os.PathLike[str] | _Readable, label: str | None) -> tuple[str, str]:
    """(TOML text, label) of a path, a resource or TOML text."""
    if isinstance(source, os.PathLike) or (
        isinstance(source, str) and "\n" not in source and source.endswith(".toml")
    ):
        path = Path(source)
        try:
            return path.read_text(encoding="utf-8"), label or str(path)
        except OSError as err:
            raise PresetError(f"{label or path}: cannot read presets ({err.strerror})") from None
    if isinstance(source, str):
        return source, label or "presets"
    return source.read_text(encoding="utf-8"), label or str(source)


def load_presets(
    source: str | os.PathLike[str] | _Readable, *, label: str | None = None
) -> dict[str, dict[str, Any]]:
    """Every preset of a TOML file, inheritance resolved: ``{name: table}``.

    Args:
        source: TOML text, a path to a ``.toml`` file, or a resource with ``read_text``.
        label: what errors call the source (default: the path, or ``presets``).

    Raises:
        PresetError: bad TOML, a top-level value that is not a table, a ``base`` that names
            no preset or that loops.
    """
    text, where = _read(source, label)
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise PresetError(f"{where}: not valid TOML ({err})") from None
    for name, table in raw.items():
        if not isinstance(table, dict):
            raise PresetError(f"{where}: {name!r} must be a preset table, got {table!r}")
        if BASE_KEY in table and not isinstance(table[BASE_KEY], str):
            raise PresetError(f"{where}: preset {name!r}: {BASE_KEY} must name a preset")
    resolved: dict[str, dict[str, Any]] = {}

    def resolve(name: str, chain: tuple[str, ...]) -> dict[str, Any]:
        if name in resolved:
            return resolved[name]
        table = dict(raw[name])
        parent = table.pop(BASE_KEY, None)
        if parent is not None:
            if parent not in raw:
                raise PresetError(
                    f"{where}: preset {name!r} has base {parent!r}, which is not a preset"
                    f" (presets: {', '.join(sorted(raw))})"
                )
            if parent in chain:
                loop = " -> ".join([*chain, name, parent])
                raise PresetError(f"{where}: preset bases loop: {loop}")
            table = merge_tables(resolve(parent, (*chain, name)), table)
        resolved[name] = table
        return table

    return {name: copy.deepcopy(resolve(name, ())) for name in raw}


def _known_options(presets: Iterable[Mapping[str, Any]], path: tuple[str, ...]) -> set[str]:
    """Keys that some preset sets in the table at ``path``."""
    known: set[str] = set()
    for table in presets:
        for key in path:
            table = table.get(key) if isinstance(table, Mapping) else None
        if isinstance(table, Mapping):
            known.update(table)
    return known


def _merge_strict(
    config: dict[str, Any],
    overrides: Mapping[str, Any],
    *,
    family: list[Mapping[str, Any]],
    path: tuple[str, ...],
    open_tables: frozenset[str],
    where: str,
) -> None:
    dotted = ".".join(path)
    is_open = any(dotted == p or dotted.startswith(p + ".") for p in open_tables)
    known = _known_options(family, path) | set(config)
    for key, value in overrides.items():
        option = ".".join((*path, key))
        if key not in known and not is_open:
            listed = ", ".join(sorted(known)) or "none"
            raise PresetError(f"{where}: unknown option {option!r}; known here: {listed}")
        current = config.get(key)
        if isinstance(current, Mapping) or (current is None and _is_table(family, path, key)):
            if not isinstance(value, Mapping):
                raise PresetError(f"{where}: option {option!r} is a table; got {value!r}")
            table = dict(current or {})
            _merge_strict(
                table,
                value,
                family=family,
                path=(*path, key),
                open_tables=open_tables,
                where=where,
            )
            config[key] = table
        elif isinstance(value, Mapping) and key in config:
            raise PresetError(f"{where}: option {option!r} is not a table; got {value!r}")
        else:
            config[key] = copy.deepcopy(value)


def _is_table(family: list[Mapping[str, Any]], path: tuple[str, ...], key: str) -> bool:
    for table in family:
        for part in path:
            table = table.get(part) if isinstance(table, Mapping) else None
        if isinstance(table, Mapping) and isinstance(table.get(key), Mapping):
            return True
    return False


def resolve_preset(
    presets: Mapping[str, Mapping[str, Any]],
    name: str,
    overrides: Mapping[str, Any] | None = None,
    *,
    label: str = "presets",
    open_tables: Iterable[str] = (),
) -> dict[str, Any]:
    """Preset ``name`` of ``presets`` (from :func:`load_presets`) with ``overrides`` merged in.

    Args:
        presets: the resolved presets of one family.
        name: the preset.
        overrides: options to change; nested tables merge key by key. An option must be one
            that some preset of the family sets at the same place (``head.cls_weight``).
        label: the family, as errors name it (``pointpillars``).
        open_tables: dotted paths of tables that take new keys, and whose sub-tables take any
            key (``head.anchors``: one table per class name).

    Raises:
        UnknownPresetError: ``name`` is not a preset (a ``KeyError`` too).
        PresetError: an unknown option, or a table given a plain value (or the reverse).
    """
    if name not in presets:
        raise UnknownPresetError(
            f"{label}: no preset {name!r}; known presets: {', '.join(sorted(presets))}"
        )
    config = copy.deepcopy(dict(presets[name]))
    _merge_strict(
        config,
        dict(overrides or {}),
        family=list(presets.values()),
        path=(),
        open_tables=frozenset(open_tables),
        where=f"{label} preset {name!r}",
    )
    return config


def record_preset(model: Any, *, name: str, preset: str, config: Mapping[str, Any]) -> Any:
    """Stamp ``model`` with the ``name`` of its family, its ``preset`` and the resolved
    ``config`` it was built from (a deep copy); returns ``model``."""
    model.name = name
    model.preset = preset
    model.config = copy.deepcopy(dict(config))
    return model
