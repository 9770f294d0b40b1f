"""Builders: ``build_rtdetr``, ``build_criterion``, ``build_postprocessor`` from the presets in
``presets.toml`` (``r18``, ``r34``, ``r50``, ``tiny``) plus keyword overrides.

Overrides: a section name (``backbone``, ``encoder``, ``decoder``, ``criterion``, ``matcher``,
``postprocessor``) with a dict merges into that section; a top-level key (``hidden_dim``,
``input_size``) replaces it; any other key must name an option of exactly one section
(``num_queries=100`` sets ``decoder.num_queries``; ``nhead`` is ambiguous, so use
``decoder={"nhead": 4}``). Presets inherit (``base = "r18"``) and overrides are strict
(:func:`cod_core.presets.resolve_preset`): an option no preset sets is a :class:`PresetError`.
The built model records ``name`` (``rtdetr``), ``preset`` (= ``variant``) and ``config``.
"""

from __future__ import annotations

from functools import cache
from importlib import resources
from typing import Any

from cod_core.presets import PresetError, load_presets, record_preset, resolve_preset

from .criterion import RTDETRCriterion
from .matcher import HungarianMatcher
from .model import RTDETR
from .postprocessor import RTDETRPostProcessor

__all__ = [
    "PresetError",
    "build_criterion",
    "build_postprocessor",
    "build_rtdetr",
    "list_variants",
    "resolve_config",
]

SECTIONS = ("backbone", "encoder", "decoder", "criterion", "matcher", "postprocessor")
TOP_LEVEL = ("hidden_dim", "input_size")
_LABEL = "RT-DETR"


@cache
def _presets() -> dict[str, Any]:
    resource = resources.files(__package__).joinpath("presets.toml")
    return load_presets(resource, label="cod_core/rtdetr/presets.toml")


def list_variants() -> list[str]:
    """Names of the presets in ``presets.toml``."""
    return sorted(_presets())


def _nested_overrides(presets: dict[str, Any], variant: str, overrides: dict[str, Any]) -> dict:
    """Bare option names (``num_queries=``) moved into the one section that has them."""
    config = presets.get(variant, {})
    nested: dict[str, Any] = {}
    for key, value in overrides.items():
        if key in SECTIONS and isinstance(value, dict):
            nested.setdefault(key, {}).update(value)
            continue
        if key in SECTIONS or key in TOP_LEVEL:
            nested[key] = value
            continue
        owners = [s for s in SECTIONS if key in config.get(s, {})]
        if len(owners) != 1:
            where = "no section" if not owners else f"sections {owners}"
            raise PresetError(
                f"override {key!r} matches {where}; pass it as <section>={{{key!r}: ...}} "
                f"with a section in {SECTIONS}"
            )
        nested.setdefault(owners[0], {})[key] = value
    return nested


def resolve_config(variant: str = "r18", **overrides: Any) -> dict[str, Any]:
    """The preset ``variant`` with ``overrides`` applied (see the module docstring)."""
    presets = _presets()
    nested = _nested_overrides(presets, variant, overrides) if variant in presets else {}
    # backbone options are PResNet's keyword arguments (return_idx, ...), which it checks itself
    return resolve_preset(presets, variant, nested, label=_LABEL, open_tables=("backbone",))


def build_rtdetr(variant: str = "r18", num_classes: int = 80, **overrides: Any) -> RTDETR:
    """An untrained RT-DETR (``r18``, ``r34``, ``r50`` as published, or ``tiny`` for CPU)."""
    if num_classes < 1:
        raise PresetError(f"num_classes must be >= 1, got {num_classes}")
    config = resolve_config(variant, **overrides)
    model = RTDETR(
        num_classes=num_classes,
        hidden_dim=int(config["hidden_dim"]),
        backbone=config["backbone"],
        encoder=config["encoder"],
        decoder=config["decoder"],
        input_size=config["input_size"],
    )
    model.variant = variant
    return record_preset(model, name="rtdetr", preset=variant, config=config)


def build_criterion(
    variant: str = "r18", num_classes: int = 80, **overrides: Any
) -> RTDETRCriterion:
    """The preset's loss (VFL + L1 + GIoU) with its Hungarian matcher."""
    config = resolve_config(variant, **overrides)
    return RTDETRCriterion(
        num_classes=num_classes,
        matcher=HungarianMatcher(**config["matcher"]),
        **config["criterion"],
    )


def build_postprocessor(variant: str = "r18", **overrides: Any) -> RTDETRPostProcessor:
    """The preset's post-processor (top-k over queries × classes)."""
    return RTDETRPostProcessor(**resolve_config(variant, **overrides)["postprocessor"])
