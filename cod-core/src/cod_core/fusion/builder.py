"""Build a :class:`ConsistencyDetector` (any registered 3D detector + RT-DETR) or the bare
image detector by name, from the presets in ``presets.toml``.

Overrides of :func:`build_consistency_detector`:

- ``fusion={...}`` or any :class:`~cod_core.fusion.config.FusionConfig` option by name
  (``negatives=True``);
- ``detector_options={...}``: keyword overrides for the detector's builder;
- ``rtdetr={...}``: overrides for RT-DETR (as :func:`cod_core.rtdetr.resolve_config` takes
  them: sections or unambiguous option names);
- ``detector_preset=...``, ``rtdetr_variant=...``: other presets than the COD preset's.
"""

from __future__ import annotations

import copy
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import fields
from functools import cache
from importlib import resources
from typing import Any

from cod_core.fusion.config import FusionConfig, FusionConfigError
from cod_core.fusion.image_detector import ImageDetector
from cod_core.fusion.model import ConsistencyDetector
from cod_core.plugins import get_detector
from cod_core.rtdetr import build_criterion, build_postprocessor, build_rtdetr, resolve_config

__all__ = [
    "build_consistency_detector",
    "build_image_detector",
    "consistency_detector_from_config",
    "list_presets",
]

_OVERRIDE_KEYS = ("fusion", "detector_options", "rtdetr", "detector_preset", "rtdetr_variant")


@cache
def _presets() -> dict[str, Any]:
    text = resources.files(__package__).joinpath("presets.toml").read_text(encoding="utf-8")
    return tomllib.loads(text)


def list_presets() -> list[str]:
    """Names of the COD presets."""
    return sorted(_presets())


def _preset(preset: str) -> dict[str, Any]:
    presets = _presets()
    if preset not in presets:
        raise FusionConfigError(
            f"unknown COD preset {preset!r}; known: {', '.join(sorted(presets))}"
        )
    return copy.deepcopy(presets[preset])


def _split_overrides(overrides: Mapping[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """``(build overrides, fusion options)``; unknown keys raise :class:`FusionConfigError`."""
    fusion_names = {f.name for f in fields(FusionConfig)}
    build, fusion = {}, {}
    for key, value in overrides.items():
        if key == "fusion":
            if not isinstance(value, Mapping):
                raise FusionConfigError("override fusion= must be a mapping of fusion options")
            fusion.update(value)
        elif key in _OVERRIDE_KEYS:
            build[key] = value
        elif key in fusion_names:
            fusion[key] = value
        else:
            raise FusionConfigError(
                f"unknown COD override {key!r}; use one of {', '.join(_OVERRIDE_KEYS)} or a "
                f"fusion option ({', '.join(sorted(fusion_names))})"
            )
    return build, fusion


def build_consistency_detector(
    *,
    detector: str,
    preset: str = "tiny",
    class_names: Sequence[str],
    **overrides: Any,
) -> ConsistencyDetector:
    """COD with the registered detector ``detector`` (see the module docstring)."""
    class_names = tuple(class_names)
    if not class_names:
        raise FusionConfigError("class_names must name at least one class")
    spec = _preset(preset)
    build, fusion_options = _split_overrides(overrides)
    detector_preset = str(build.get("detector_preset", spec["detector_preset"]))
    variant = str(build.get("rtdetr_variant", spec["rtdetr_variant"]))
    detector_options = dict(build.get("detector_options") or {})
    rtdetr_overrides = dict(build.get("rtdetr") or {})
    fusion = FusionConfig.from_dict({**spec.get("fusion", {}), **fusion_options})

    detector3d = get_detector(detector).create(detector_preset, class_names, **detector_options)
    image_head = build_rtdetr(variant, num_classes=len(class_names), **rtdetr_overrides)
    criterion = build_criterion(variant, num_classes=len(class_names), **rtdetr_overrides)
    postprocessor = build_postprocessor(variant, **rtdetr_overrides)
    config = {
        "kind": "cod",
        "detector": detector,
        "preset": preset,
        "class_names": list(class_names),
        "detector_preset": detector_preset,
        "detector_options": detector_options,
        "rtdetr_variant": variant,
        "rtdetr": rtdetr_overrides,
        "rtdetr_config": resolve_config(variant, **rtdetr_overrides),
        "fusion": fusion.to_dict(),
    }
    return ConsistencyDetector(
        detector3d=detector3d,
        image_head=image_head,
        criterion=criterion,
        postprocessor=postprocessor,
        fusion=fusion,
        name=f"cod:{detector}",
        preset=preset,
        config=config,
    )


def consistency_detector_from_config(config: Mapping[str, Any]) -> ConsistencyDetector:
    """Rebuild from a :attr:`ConsistencyDetector.config` (e.g. read from a checkpoint)."""
    return build_consistency_detector(
        detector=config["detector"],
        preset=config["preset"],
        class_names=config["class_names"],
        detector_preset=config["detector_preset"],
        detector_options=config.get("detector_options", {}),
        rtdetr_variant=config["rtdetr_variant"],
        rtdetr=config.get("rtdetr", {}),
        fusion=config["fusion"],
    )


def build_image_detector(
    *, preset: str = "tiny", class_names: Sequence[str], **overrides: Any
) -> ImageDetector:
    """The bare RT-DETR of COD preset ``preset`` (its ``rtdetr_variant``); ``overrides`` go to
    RT-DETR (``rtdetr_variant=...`` picks another variant)."""
    class_names = tuple(class_names)
    if not class_names:
        raise FusionConfigError("class_names must name at least one class")
    variant = str(overrides.pop("rtdetr_variant", _preset(preset)["rtdetr_variant"]))
    model = build_rtdetr(variant, num_classes=len(class_names), **overrides)
    config = {
        "kind": "image",
        "preset": preset,
        "class_names": list(class_names),
        "rtdetr_variant": variant,
        "rtdetr": dict(overrides),
        "rtdetr_config": resolve_config(variant, **overrides),
    }
    return ImageDetector(
        model=model,
        criterion=build_criterion(variant, num_classes=len(class_names), **overrides),
        postprocessor=build_postprocessor(variant, **overrides),
        class_names=class_names,
        preset=preset,
        config=config,
    )
