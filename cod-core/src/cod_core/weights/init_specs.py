"""``--init image=PATH`` / ``--init lidar=PATH``: upstream weights into a model before training.

A spec is ``ROLE=PATH`` or ``ROLE:SPCONV_LAYOUT=PATH``:

- ``image=PATH``: RT-DETR weights (an official COCO checkpoint, or an ImageNet PResNet
  backbone) into the image branch: a ``ConsistencyDetector``'s ``image_head`` or an
  ``ImageDetector``'s RT-DETR;
- ``lidar=PATH``: OpenPCDet weights into the 3D detector: a ``ConsistencyDetector``'s
  ``detector3d`` or a bare Detector3D; ``lidar:spconv1=PATH`` names the sparse-conv layout
  (see :mod:`.spconv_layout`; default ``spconv2``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from torch import nn

from .loader import load_upstream_weights
from .report import LoadReport, WeightsError
from .spconv_layout import SPCONV_LAYOUTS
from .targets import find_rtdetr

__all__ = [
    "InitSpec",
    "apply_init_specs",
    "apply_run_init",
    "merge_model_overrides",
    "parse_init_spec",
]

_SOURCES = {"image": "rtdetr", "lidar": "openpcdet"}


@dataclass(frozen=True, kw_only=True)
class InitSpec:
    """One parsed ``--init`` spec."""

    role: str  #: "image" or "lidar"
    path: str
    spconv_layout: str = "spconv2"


def parse_init_spec(spec: str) -> InitSpec:
    """``"image=PATH"``, ``"lidar=PATH"`` or ``"lidar:spconv1=PATH"`` as an :class:`InitSpec`.

    Raises:
        WeightsError: no ``=``, an unknown role or layout, an empty path.
    """
    head, sep, path = str(spec).partition("=")
    role, _, layout = head.strip().partition(":")
    if not sep or not path.strip():
        raise WeightsError(f"--init {spec!r}: expected image=PATH or lidar=PATH")
    if role not in _SOURCES:
        raise WeightsError(f"--init {spec!r}: unknown role {role!r}; use image= or lidar=")
    layout = layout or "spconv2"
    if layout not in SPCONV_LAYOUTS:
        raise WeightsError(
            f"--init {spec!r}: unknown spconv layout {layout!r}; use {', '.join(SPCONV_LAYOUTS)}"
        )
    if role == "image" and layout != "spconv2":
        raise WeightsError(f"--init {spec!r}: a spconv layout applies to lidar= only")
    return InitSpec(role=role, path=path.strip(), spconv_layout=layout)


def _has_detector3d(model: nn.Module) -> bool:
    return isinstance(getattr(model, "detector3d", None), nn.Module) or (
        find_rtdetr(model) is None and hasattr(model, "class_names")
    )


def apply_init_specs(model: nn.Module, specs: Sequence[str]) -> list[LoadReport]:
    """Load each ``--init`` spec into its part of ``model`` (one report per spec, in order).

    Every spec is parsed and checked against the model before anything is loaded.

    Raises:
        WeightsError: a bad spec, a role given twice, a role the model has no part for
            (``image=`` for a bare 3D detector, ``lidar=`` for an image detector), a
            checkpoint of which no tensor loads, or any load error of
            :func:`~cod_core.weights.load_upstream_weights`.
    """
    parsed = [parse_init_spec(s) for s in specs]
    roles = [p.role for p in parsed]
    for role in set(roles):
        if roles.count(role) > 1:
            raise WeightsError(f"--init {role}= given {roles.count(role)} times")
    kind = type(model).__name__
    for spec in parsed:
        if spec.role == "image" and find_rtdetr(model) is None:
            raise WeightsError(f"--init image=: the model ({kind}) has no image branch")
        if spec.role == "lidar" and not _has_detector3d(model):
            raise WeightsError(f"--init lidar=: the model ({kind}) has no LiDAR detector")
    reports = []
    for spec in parsed:
        report = load_upstream_weights(
            model, spec.path, source=_SOURCES[spec.role], spconv_layout=spec.spconv_layout
        )
        weights = [k for k in report.loaded if not k.endswith("num_batches_tracked")]
        if not weights:  # the run would train from scratch, saying so only in its log (BN
            # step counters alone are no weights: a checkpoint of another model has them too)
            total = len(report.missing) + len(report.reinitialized) + len(report.shape_mismatched)
            raise WeightsError(
                f"--init {spec.role}={spec.path}: none of the {total} tensors of {report.target}"
                f" loaded ({report.checkpoint_kind}; {len(report.unexpected)} of its keys map to"
                " nothing here): is it a checkpoint of this model?"
            )
        reports.append(report)
    return reports


def merge_model_overrides(
    overrides: Mapping[str, Any], reports: Sequence[LoadReport]
) -> dict[str, Any]:
    """``overrides`` (a run config's ``model.overrides``) with every report's
    ``model_overrides`` merged in, tables key by key; the input is not changed."""

    def merge(base: Mapping[str, Any], extra: Mapping[str, Any]) -> dict[str, Any]:
        out = dict(base)
        for key, value in extra.items():
            if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
                out[key] = merge(out[key], value)
            else:
                out[key] = dict(value) if isinstance(value, Mapping) else value
        return out

    merged = dict(overrides)
    for report in reports:
        merged = merge(merged, report.model_overrides)
    return merged


def apply_run_init(model: nn.Module, config: dict[str, Any]) -> list[LoadReport]:
    """A run config's ``model.init`` specs loaded into ``model``; the options the weights need
    (RT-DETR's upstream-compatible mode) are merged into ``config["model"]["overrides"]`` so
    that a model rebuilt from the config computes the same."""
    specs = list(config["model"]["init"])
    if not specs:
        return []
    reports = apply_init_specs(model, specs)
    table = config["model"]
    table["overrides"] = merge_model_overrides(table["overrides"], reports)
    return reports
