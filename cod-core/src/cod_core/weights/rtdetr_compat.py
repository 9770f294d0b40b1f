"""RT-DETR's upstream-compatible mode, switched on for imported upstream weights.

Two options of our RT-DETR (defaults off, our own training) make it compute what upstream
RT-DETR computes with the same weights:

- ``encoder.pos_embed_row_first``: the AIFI sine position embedding with the row coordinate
  in the first half of the channels (upstream on square maps);
- ``decoder.topk_invalid_anchors``: invalid anchors keep a ``+inf`` box logit and are not
  masked out of the top-k query selection.

The options are set on the modules and written into every config that records them (the
RT-DETR's resolved ``config``, and a wrapper's ``config["rtdetr"]`` overrides and
``config["rtdetr_config"]``), so a model rebuilt from that config computes the same.
"""

from __future__ import annotations

from typing import Any

from torch import nn

__all__ = ["UPSTREAM_COMPAT_OPTIONS", "set_rtdetr_upstream_compat"]

#: RT-DETR overrides (as ``build_rtdetr`` takes them) of the upstream-compatible mode
UPSTREAM_COMPAT_OPTIONS: dict[str, dict[str, bool]] = {
    "encoder": {"pos_embed_row_first": True},
    "decoder": {"topk_invalid_anchors": True},
}


def _merge_into(target: dict[str, Any], extra: dict[str, dict[str, Any]]) -> None:
    for section, options in extra.items():
        target[section] = {**dict(target.get(section) or {}), **options}


def set_rtdetr_upstream_compat(
    rtdetr: nn.Module, *, holder: nn.Module | None = None, enabled: bool = True
) -> dict[str, Any]:
    """Switch ``rtdetr`` (an :class:`~cod_core.rtdetr.RTDETR`) to upstream's behaviour (or back).

    ``holder`` is the model that contains it (an ``ImageDetector`` or ``ConsistencyDetector``,
    or the RT-DETR itself). Returns the options to merge into the run config's
    ``model.overrides`` for that holder (``{"encoder": ..., "decoder": ...}`` for an RT-DETR
    or an image detector, ``{"rtdetr": {...}}`` for a consistency detector).
    """
    options = {
        section: {name: enabled for name in names}
        for section, names in UPSTREAM_COMPAT_OPTIONS.items()
    }
    rtdetr.encoder.pos_embed_row_first = enabled
    rtdetr.decoder.query_selection.topk_invalid_anchors = enabled
    if isinstance(getattr(rtdetr, "config", None), dict) and rtdetr.config:
        _merge_into(rtdetr.config, options)
    holder = rtdetr if holder is None else holder
    config = getattr(holder, "config", None)
    if holder is not rtdetr and isinstance(config, dict):
        if not isinstance(config.get("rtdetr"), dict):
            config["rtdetr"] = {}
        _merge_into(config["rtdetr"], options)
        if isinstance(config.get("rtdetr_config"), dict):
            _merge_into(config["rtdetr_config"], options)
    if holder is not rtdetr and hasattr(holder, "detector3d"):
        return {"rtdetr": options}
    return options
