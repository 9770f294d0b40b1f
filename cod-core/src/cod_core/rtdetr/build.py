"""Builders: ``build_rtdetr``, ``build_criterion``, ``build_postprocessor`` from the presets in
``presets.toml`` (``r18``, ``r34``, ``r50``, ``tiny``) plus keyword overrides.

Overrides: a section name (``backbone``, ``encoder``, ``decoder``, ``criterion``, ``matcher``,
``postprocessor``) with a dict merges into that section; a top-level key (``hidden_dim``,
``input_size``) replaces it; any other key must name an option of exactly one section
(``num_queries=100`` sets ``decoder.num_queries``; ``nhead`` is ambiguous, so use
``decoder={"nhead": 4}``).
"""

from __future__ import annotations

import copy
import tomllib
from functools import cache
from importlib import resources
from typing import Any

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


class PresetError(ValueError):
    """Unknown variant or override."""


@cache
def _presets() -> dict[str, Any]:
    text = resources.files(__package__).joinpath("presets.toml").read_text(encoding="utf-8")
    return tomllib.loads(text)


def list_variants() -> list[str]:
    """Names of the presets in ``presets.toml``."""
    return sorted(_presets())


def resolve_config(variant: str = "r18", **overrides: Any) -> dict[str, Any]:
    """The preset ``variant`` with ``overrides`` applied (see the module docstring)."""
    presets = _presets()
    if variant not in presets:
        raise PresetError(
            f"unknown RT-DETR variant {variant!r}; known: {', '.join(sorted(presets))}"
        )
    config = copy.deepcopy(presets[variant])
    for key, value in overrides.items():
        if key in SECTIONS:
            if not isinstance(value, dict):
                raise PresetError(f"override {key}= must be a dict of {key} options")
            unknown = sorted(set(value) - set(config[key]))
            if unknown and key != "backbone":
                raise PresetError(
                    f"unknown {key} option(s) {unknown}; known: {sorted(config[key])}"
                )
            config[key].update(value)
        elif key in TOP_LEVEL:
            config[key] = value
        else:
            owners = [s for s in SECTIONS if key in config[s]]
            if len(owners) != 1:
                where = "no section" if not owners else f"sections {owners}"
                raise PresetError(
                    f"override {key!r} matches {where}; pass it as <section>={{{key!r}: ...}} "
                    f"with a section in {SECTIONS}"
                )
            config[owners[0]][key] = value
    return config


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
    model.config = config
    return model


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
