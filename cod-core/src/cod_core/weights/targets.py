"""Which module of a model upstream weights go into, and that module's key map.

- RT-DETR weights go into an RT-DETR: the model itself, an ``ImageDetector``'s ``model`` or a
  ``ConsistencyDetector``'s ``image_head``; an ImageNet backbone file into its ``backbone``.
- OpenPCDet weights go into a 3D detector: the model itself or a ``ConsistencyDetector``'s
  ``detector3d``, through ``cod_detectors.models.<name>_openpcdet_keys``.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

from torch import Tensor, nn

from .checkpoint_file import UpstreamState
from .report import WeightsError
from .rtdetr_keys import rtdetr_class_head_keys, rtdetr_key_map

__all__ = ["OPENPCDET_DETECTORS", "UpstreamKeyMap", "find_rtdetr", "resolve_key_map"]

#: detectors with an OpenPCDet key map, and the module that holds it
OPENPCDET_DETECTORS = {
    "pointpillars": "cod_detectors.models.pointpillars_openpcdet_keys",
    "second": "cod_detectors.models.second_openpcdet_keys",
    "pillarnet": "cod_detectors.models.pillarnet_openpcdet_keys",
}


@dataclass(frozen=True, kw_only=True)
class UpstreamKeyMap:
    """How one module's state dict reads an upstream checkpoint.

    Attributes:
        module: the module loaded into; ``keys`` are its ``state_dict()`` keys.
        target: its name in the model (``"image_head"``, ``"detector3d"``, ``"model"``...).
        checkpoint_kind: what the checkpoint is (for the report).
        keys: ``{our key: upstream key}``.
        class_head: our keys whose shape follows the class count.
        class_count_key: the class-head key whose first dimension is proportional to the class
            count (to tell the checkpoint's count), or None.
        num_classes: the model's class count.
        sparse_conv: our sparse-conv weight keys (KRSC), converted from ``spconv_layout``.
        transforms: ``{our key: upstream tensor -> our tensor}`` where layouts differ.
        upstream_only: checkpoint keys with no counterpart by design.
        full_rtdetr: a whole RT-DETR (its upstream-compatible mode applies).
        rtdetr_holder: the module whose config records RT-DETR's options, for that mode.
    """

    module: nn.Module
    target: str
    checkpoint_kind: str
    keys: dict[str, str]
    class_head: frozenset[str] = frozenset()
    class_count_key: str | None = None
    num_classes: int = 0
    sparse_conv: frozenset[str] = frozenset()
    transforms: Mapping[str, Callable[[Tensor], Tensor]] = field(default_factory=dict)
    upstream_only: tuple[str, ...] = ()
    full_rtdetr: bool = False
    rtdetr_holder: nn.Module | None = None


def find_rtdetr(model: nn.Module) -> tuple[nn.Module, str, nn.Module] | None:
    """``(rtdetr, its name, the module whose config records it)`` or None."""
    from cod_core.rtdetr import RTDETR

    if isinstance(model, RTDETR):
        return model, "rtdetr", model
    for name in ("image_head", "model"):
        inner = getattr(model, name, None)
        if isinstance(inner, RTDETR):
            return inner, name, model
    return None


def _rtdetr_map(model: nn.Module, state: UpstreamState) -> UpstreamKeyMap:
    from cod_core.rtdetr.backbone import PResNet

    keys = list(state.tensors)
    backbone_file = not any(k.startswith(("backbone.", "encoder.", "decoder.")) for k in keys)
    if isinstance(model, PResNet):
        rtdetr, name, holder, backbone = None, "backbone", None, model
    else:
        found = find_rtdetr(model)
        if found is None:
            raise WeightsError(
                f"RT-DETR weights, but the model ({type(model).__name__}) has no RT-DETR",
                path=state.path,
            )
        rtdetr, name, holder = found
        backbone = rtdetr.backbone
    if backbone_file or rtdetr is None:
        prefix = "" if backbone_file else "backbone."
        mapping = {k: prefix + v for k, v in rtdetr_key_map(backbone, prefix="backbone.").items()}
        return UpstreamKeyMap(
            module=backbone,
            target=name if rtdetr is None else f"{name}.backbone",
            checkpoint_kind="RT-DETR PResNet backbone" if backbone_file else "RT-DETR full model",
            keys=mapping,
        )
    return UpstreamKeyMap(
        module=rtdetr,
        target=name,
        checkpoint_kind="RT-DETR full model",
        keys=rtdetr_key_map(rtdetr),
        class_head=rtdetr_class_head_keys(rtdetr),
        class_count_key="decoder.query_selection.enc_score_head.weight",
        num_classes=int(rtdetr.num_classes),
        full_rtdetr=True,
        rtdetr_holder=holder,
    )


def _openpcdet_map(model: nn.Module, state: UpstreamState) -> UpstreamKeyMap:
    detector, target = model, None
    inner = getattr(model, "detector3d", None)
    if isinstance(inner, nn.Module):
        detector, target = inner, "detector3d"
    name = getattr(detector, "name", None)
    target = target or str(name)
    if name not in OPENPCDET_DETECTORS:
        what = f"detector {name!r}" if isinstance(name, str) else type(detector).__name__
        raise WeightsError(
            f"OpenPCDet weights, but {what} has no OpenPCDet key map (known: "
            f"{', '.join(OPENPCDET_DETECTORS)})",
            path=state.path,
        )
    keys_module = importlib.import_module(OPENPCDET_DETECTORS[name])
    from cod_detectors.models.detector_openpcdet_keys import sparse_conv_weight_keys

    try:
        mapping = keys_module.openpcdet_key_map(detector)
    except KeyError as err:
        raise WeightsError(
            f"{name} model does not match its OpenPCDet map: {err}", path=state.path
        ) from None
    transforms = getattr(keys_module, "openpcdet_value_transforms", None)
    class_head = keys_module.openpcdet_class_head_keys(detector)
    # anchors per location = 2 rotations × classes: conv_box's channels (7 per anchor) are
    # linear in the class count (conv_cls's, anchors × classes, are not)
    count_key = next((k for k in sorted(class_head) if k.endswith("conv_box.weight")), None)
    return UpstreamKeyMap(
        module=detector,
        target=target,
        checkpoint_kind=f"OpenPCDet {name}",
        keys=mapping,
        class_head=class_head,
        class_count_key=count_key,
        num_classes=len(detector.class_names),
        sparse_conv=sparse_conv_weight_keys(detector),
        transforms=transforms(detector) if transforms is not None else {},
        upstream_only=tuple(keys_module.OPENPCDET_ONLY_KEYS),
    )


def resolve_key_map(model: nn.Module, state: UpstreamState) -> UpstreamKeyMap:
    """The key map for loading ``state`` into ``model``.

    Raises:
        WeightsError: the model has no part these weights fit (RT-DETR weights for a LiDAR
            detector, a detector without an OpenPCDet map, ...).
    """
    if state.source == "rtdetr":
        return _rtdetr_map(model, state)
    return _openpcdet_map(model, state)
