"""The model of a run config: a ConsistencyDetector (``cod``), a bare Detector3D (``lidar``) or
a bare RT-DETR (``image``), built from the config's ``model`` table."""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any

import torch
from torch import nn

from cod_core.engine.config import ConfigError
from cod_core.errors import CodInputError, UnknownPluginError

__all__ = ["build_model", "count_parameters", "input_size", "model_identity", "unwrap"]


def model_identity(config: Mapping[str, Any]) -> dict[str, Any]:
    """What a checkpoint's weights belong to: kind, detector, preset, class list, overrides."""
    model = config["model"]
    return {
        "kind": model["kind"],
        "detector": None if model["kind"] == "image" else model["detector"],
        "preset": model["preset"],
        "class_names": list(model["class_names"]),
        "overrides": dict(model.get("overrides", {})),
    }


def _fusion_builder(name: str):
    try:
        import cod_core.fusion as fusion

        return getattr(fusion, name)
    except (ImportError, AttributeError):
        raise ConfigError(
            f"model.kind needs cod_core.fusion.{name}, which this installation does not provide"
        ) from None


def _plugin_of(spec: Mapping[str, Any], kind: str) -> str:
    """``", plugin NAME"`` when a plugin, not cod-detectors, registered the 3D detector."""
    if kind == "image":
        return ""
    from cod_core.plugins import get_detector

    try:
        plugin = get_detector(spec["detector"]).plugin
    except Exception:  # only words for a message
        return ""
    return f", plugin {plugin}" if plugin and plugin != "cod-detectors" else ""


def build_model(config: Mapping[str, Any]) -> nn.Module:
    """The untrained model of ``config["model"]`` (on the CPU, in training mode).

    Raises:
        ConfigError: unknown detector or preset, bad preset override.
    """
    spec = config["model"]
    kind, class_names = spec["kind"], tuple(spec["class_names"])
    overrides = dict(spec.get("overrides", {}))
    try:
        if kind == "lidar":
            from cod_core.plugins import get_detector

            model = get_detector(spec["detector"]).create(spec["preset"], class_names, **overrides)
        elif kind == "cod":
            build = _fusion_builder("build_consistency_detector")
            model = build(
                detector=spec["detector"],
                preset=spec["preset"],
                class_names=class_names,
                **overrides,
            )
        else:
            build = _fusion_builder("build_image_detector")
            model = build(preset=spec["preset"], class_names=class_names, **overrides)
    except UnknownPluginError as err:
        raise ConfigError(f"model.detector: {err}") from None
    except CodInputError:
        raise
    except Exception as err:  # a builder's own failure (a plugin's, or a bad override's
        # ZeroDivisionError / IndexError): one line naming the model and the plugin, or with
        # COD_DEBUG=1 the traceback (a bug in a builder is not the user's input)
        if os.environ.get("COD_DEBUG"):
            raise
        message = err.args[0] if isinstance(err, KeyError) and err.args else err
        if not isinstance(err, (KeyError, TypeError, ValueError)):
            message = f"building it failed: {type(err).__name__}: {err}"
        raise ConfigError(
            f"model ({kind} {spec['detector']!r} {spec['preset']!r}{_plugin_of(spec, kind)}): "
            f"{message}"
        ) from None
    if not isinstance(model, nn.Module):
        raise ConfigError(
            f"model builder for {kind!r} returned {type(model).__name__}, not a Module"
        )
    return model.train()


def input_size(model: nn.Module) -> tuple[int, int] | None:
    """The (H, W) the model wants its images collated at; None for a LiDAR-only model."""
    size = getattr(model, "input_size", None)
    return None if size is None else (int(size[0]), int(size[1]))


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


def unwrap(model: nn.Module) -> nn.Module:
    """The model inside a DistributedDataParallel wrapper (or the model itself)."""
    return model.module if isinstance(model, torch.nn.parallel.DistributedDataParallel) else model
