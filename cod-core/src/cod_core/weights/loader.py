"""``load_upstream_weights``: official RT-DETR or OpenPCDet weights into our models.

Like OpenPCDet's checkpoint loading, a load goes tensor by tensor through an explicit key
map (:mod:`.rtdetr_keys`, ``cod_detectors.models.*_openpcdet_keys``), converts layouts that
differ (sparse-conv weights, PillarNet's encoder columns) and reports what it could not load
instead of failing: missing, unexpected and shape-mismatched keys, and the class head, which
is left at the model's initialization when the class count differs.
"""

from __future__ import annotations

from collections.abc import Mapping
from os import PathLike
from typing import Any

import torch
from torch import Tensor, nn

from .checkpoint_file import read_upstream_state
from .report import LoadReport, ShapeMismatch, WeightsError
from .rtdetr_compat import set_rtdetr_upstream_compat
from .spconv_layout import resolve_spconv_layout, to_krsc
from .targets import UpstreamKeyMap, resolve_key_map

__all__ = ["load_upstream_weights"]

_LAYOUT_NAMES = {
    "spconv1": "spconv 1.x (RSCK)",
    "spconv2_native": "spconv 2.0/2.1 native (RSKC)",
}


def _checkpoint_class_count(
    key_map: UpstreamKeyMap, tensors: Mapping[str, Tensor], own
) -> int | None:
    key = key_map.class_count_key
    if key is None or key_map.keys.get(key) not in tensors or key_map.num_classes < 1:
        return None
    ours_rows, theirs_rows = own[key].shape[0], tensors[key_map.keys[key]].shape[0]
    if ours_rows % key_map.num_classes:
        return None
    per_class = ours_rows // key_map.num_classes
    return theirs_rows // per_class if theirs_rows % per_class == 0 else None


def load_upstream_weights(
    model: nn.Module,
    path_or_state_dict: str | PathLike[str] | Mapping[str, Any],
    *,
    source: str = "auto",
    strict_shapes: bool = False,
    spconv_layout: str = "spconv2",
    upstream_compat: bool | None = None,
) -> LoadReport:
    """Load an upstream checkpoint into ``model`` and say what happened.

    Args:
        model: an RT-DETR, an ``ImageDetector``, a ``ConsistencyDetector`` (its ``image_head``
            for RT-DETR weights, its ``detector3d`` for OpenPCDet weights), a PointPillars,
            SECOND or PillarNet, or a PResNet backbone.
        path_or_state_dict: a checkpoint file (read with ``torch.load(weights_only=True)``)
            or an already loaded checkpoint / state dict. RT-DETR weights are taken from
            ``["ema"]["module"]``, else ``["model"]``, else the dict itself (the ImageNet
            backbone files); OpenPCDet weights from ``["model_state"]``.
        source: ``"rtdetr"``, ``"openpcdet"`` or ``"auto"`` (from the entry and key names).
        strict_shapes: raise instead of reporting a shape mismatch outside the class head.
        spconv_layout: the layout of OpenPCDet sparse-conv weights: ``"spconv2"`` (KRSC, the
            default, as the ``upstream_keys`` fixtures), ``"spconv1"``, ``"spconv2_native"``
            or ``"auto"`` (see :mod:`.spconv_layout`).
        upstream_compat: switch RT-DETR to upstream's position-embedding layout and top-k
            (:mod:`.rtdetr_compat`); None (default) = on exactly when a full upstream RT-DETR
            is loaded.

    Returns:
        A :class:`LoadReport`; ``report.summary()`` is one paragraph for the log. Tensors not
        loaded keep the model's values.

    Raises:
        WeightsError: unreadable file, no weights in it, weights that fit no part of the model,
            an unknown option, or (``strict_shapes``) a shape mismatch. Nothing is loaded then.
    """
    state = read_upstream_state(path_or_state_dict, source=source)
    key_map = resolve_key_map(model, state)
    tensors = state.tensors
    own = key_map.module.state_dict(keep_vars=False)
    sparse_present = {
        k: (tensors[key_map.keys[k]], tuple(own[k].shape))
        for k in key_map.sparse_conv
        if key_map.keys.get(k) in tensors
    }
    layout = resolve_spconv_layout(spconv_layout, sparse_present, path=state.path)

    report = LoadReport(
        path=state.path,
        source=state.source,
        checkpoint_kind=key_map.checkpoint_kind,
        entry=state.entry,
        target=key_map.target,
    )
    values: dict[str, Tensor] = {}
    class_head_mismatch = False
    used: set[str] = set()
    absent_counters = 0
    for ours, theirs in key_map.keys.items():
        if theirs not in tensors:
            if ours.endswith("num_batches_tracked"):
                absent_counters += 1  # optional upstream (converted checkpoints lack them)
            else:
                report.missing.append(ours)
            continue
        used.add(theirs)
        value = tensors[theirs]
        if ours in key_map.sparse_conv:
            value = to_krsc(value, layout)
        if ours in key_map.transforms:
            value = key_map.transforms[ours](value)
        if tuple(value.shape) == tuple(own[ours].shape):
            values[ours] = value
            continue
        if ours in key_map.class_head:
            class_head_mismatch = True
            continue
        report.shape_mismatched.append(
            ShapeMismatch(
                key=ours,
                upstream_key=theirs,
                upstream_shape=tuple(tensors[theirs].shape),
                model_shape=tuple(own[ours].shape),
            )
        )
    if class_head_mismatch:  # all or nothing: the class head is re-initialized as a whole
        report.reinitialized = sorted(k for k in key_map.class_head if k in own)
        for key in report.reinitialized:
            values.pop(key, None)
        report.class_counts = (
            _checkpoint_class_count(key_map, tensors, own),
            key_map.num_classes,
        )
    report.ignored = [k for k in tensors if k in key_map.upstream_only]
    report.unexpected = [k for k in tensors if k not in used and k not in key_map.upstream_only]
    if strict_shapes and report.shape_mismatched:
        raise WeightsError(
            f"{len(report.shape_mismatched)} shape mismatches (strict_shapes), first: "
            f"{report.shape_mismatched[0]}",
            path=state.path,
        )
    bad = [
        k for k, v in values.items() if v.is_floating_point() and not bool(torch.isfinite(v).all())
    ]
    if bad:  # a diverged upstream run: training from it fails later as "loss is nan"
        raise WeightsError(
            f"NaN or infinity in {len(bad)} of its tensors ({', '.join(bad[:3])}): a checkpoint "
            "of a diverged run?",
            path=state.path,
        )
    with torch.no_grad():
        for key, value in values.items():
            own[key].copy_(value)
    report.loaded = [k for k in key_map.keys if k in values]
    _add_notes(report, key_map, layout, sparse_present, absent_counters, spconv_layout)
    compat = key_map.full_rtdetr if upstream_compat is None else upstream_compat
    if compat and key_map.full_rtdetr:
        report.model_overrides = set_rtdetr_upstream_compat(
            key_map.module, holder=key_map.rtdetr_holder
        )
        report.notes.append(
            "RT-DETR upstream-compatible mode on (position embedding row first, invalid "
            "anchors in the top-k); recorded in the model's config."
        )
    return report


def _add_notes(
    report: LoadReport,
    key_map: UpstreamKeyMap,
    layout: str,
    sparse_present: Mapping[str, tuple[Tensor, tuple[int, ...]]],
    absent_counters: int,
    requested_layout: str,
) -> None:
    if sparse_present and layout in _LAYOUT_NAMES:
        report.notes.append(
            f"{len(sparse_present)} sparse-conv weights converted from {_LAYOUT_NAMES[layout]} "
            "to KRSC."
        )
    mismatched = {m.key for m in report.shape_mismatched}
    if requested_layout == "spconv2" and mismatched & set(sparse_present):
        fits = [
            name
            for name in _LAYOUT_NAMES
            if all(tuple(to_krsc(w, name).shape) == s for w, s in sparse_present.values())
        ]
        if fits:
            report.notes.append(
                f"The sparse-conv weights fit {' or '.join(_LAYOUT_NAMES[f] for f in fits)}: "
                f"pass spconv_layout='{fits[0]}'."
            )
    if absent_counters:
        report.notes.append(
            f"{absent_counters} BatchNorm num_batches_tracked counters absent upstream (optional), "
            "kept."
        )
