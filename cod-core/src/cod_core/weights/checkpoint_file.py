"""Reading an upstream checkpoint: the file, the entry that holds the weights, their source.

RT-DETR checkpoints keep the weights under ``["ema"]["module"]`` or ``["model"]``; OpenPCDet
under ``["model_state"]``; the ImageNet backbone files of RT-DETR are a bare state dict. Files
are read with ``torch.load(weights_only=True)`` on the CPU.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass
from os import PathLike
from pathlib import Path
from typing import Any

import torch
from torch import Tensor

from .report import WeightsError

__all__ = ["SOURCES", "UpstreamState", "read_upstream_state"]

SOURCES = ("rtdetr", "openpcdet", "auto")

_OPENPCDET_PREFIXES = ("vfe.", "backbone_3d.", "backbone_2d.", "dense_head.", "map_to_bev")
_RTDETR_PREFIXES = (
    "backbone.conv1.",
    "backbone.res_layers.",
    "conv1.conv1_1.",
    "res_layers.",
    "decoder.dec_",
    "encoder.encoder.",
)


@dataclass(frozen=True, kw_only=True)
class UpstreamState:
    """The weights of one checkpoint: ``tensors`` by upstream key, the ``entry`` they were
    under (``"ema.module"``, ``"model"``, ``"model_state"``, ``""`` for a bare state dict), the
    ``source`` (``"rtdetr"`` or ``"openpcdet"``) and ``path`` (for messages)."""

    tensors: dict[str, Tensor]
    entry: str
    source: str
    path: str


def _load_file(path: Path) -> Any:
    if not path.exists():
        raise WeightsError("weights file not found", path=path)
    if not path.is_file():
        raise WeightsError("weights path is not a regular file", path=path)
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises many types for a damaged or foreign file
        text = str(err).strip()
        unsupported = re.search(r"Unsupported global: GLOBAL (\S+)", text)
        if unsupported:
            raise WeightsError(
                "holds objects that torch.load(weights_only=True) refuses to unpickle "
                f"({unsupported.group(1)}); save only the weights (e.g. torch.save("
                "{'model_state': ckpt['model_state']}, NEW_PATH)) and load that",
                path=path,
            ) from None
        unpickler = re.search(r"WeightsUnpickler error:\s*([^\n]+)", text)
        if unpickler:
            detail = unpickler.group(1).strip()
        else:
            detail = text.splitlines()[0] if text else type(err).__name__
        raise WeightsError(
            f"not a readable torch checkpoint (corrupt, truncated, or not saved by torch.save?): "
            f"{detail[:160]}",
            path=path,
        ) from None


def _unpack(obj: Any, *, path: str) -> tuple[Mapping[str, Any], str, str | None]:
    """``(state dict, entry, source hint)``."""
    if not isinstance(obj, Mapping):
        raise WeightsError(f"holds a {type(obj).__name__}, not a checkpoint dict", path=path)
    if obj.get("format") == "cod-checkpoint":
        raise WeightsError(
            "a COD checkpoint (written by cod train), not upstream weights: continue it with "
            "--resume or load it with cod_core.engine.load_checkpoint",
            path=path,
        )
    if isinstance(obj.get("model_state"), Mapping):
        return obj["model_state"], "model_state", "openpcdet"
    ema = obj.get("ema")
    if isinstance(ema, Mapping) and isinstance(ema.get("module"), Mapping):
        return ema["module"], "ema.module", "rtdetr"
    if isinstance(obj.get("model"), Mapping):
        return obj["model"], "model", "rtdetr"
    if isinstance(obj.get("state_dict"), Mapping):
        return obj["state_dict"], "state_dict", None
    if obj and all(isinstance(v, Tensor) for v in obj.values()):
        return obj, "", None
    top = ", ".join(repr(k) for k in list(obj)[:6]) or "none"
    raise WeightsError(
        "no weights found: expected 'model_state' (OpenPCDet), 'ema'/'model' (RT-DETR) or a "
        f"state dict of tensors; top-level keys: {top}",
        path=path,
    )


def _guess_source(keys: list[str]) -> str | None:
    if any(k.startswith(_OPENPCDET_PREFIXES) for k in keys):
        return "openpcdet"
    if any(k.startswith(_RTDETR_PREFIXES) for k in keys):
        return "rtdetr"
    return None


def read_upstream_state(
    path_or_state_dict: str | PathLike[str] | Mapping[str, Any], *, source: str = "auto"
) -> UpstreamState:
    """The weights in a checkpoint file or an already loaded checkpoint / state dict.

    Raises:
        WeightsError: missing or unreadable file, no weights in it, a non-tensor entry, an
            unknown ``source``, or a checkpoint of the other source than ``source``.
    """
    if source not in SOURCES:
        raise WeightsError(f"unknown weights source {source!r}; use one of {', '.join(SOURCES)}")
    if isinstance(path_or_state_dict, Mapping):
        path, obj = "<state dict>", path_or_state_dict
    else:
        path = str(path_or_state_dict)
        obj = _load_file(Path(path_or_state_dict))
    state, entry, hint = _unpack(obj, path=path)
    tensors: dict[str, Tensor] = {}
    for key, value in state.items():
        if not isinstance(key, str) or not isinstance(value, Tensor):
            where = f"[{entry}]" if entry else ""
            raise WeightsError(
                f"entry {key!r}{where} is a {type(value).__name__}, not a tensor", path=path
            )
        tensors[key] = value
    if not tensors:
        raise WeightsError(f"no tensors under [{entry}]" if entry else "no tensors", path=path)
    found = hint or _guess_source(list(tensors))
    if source == "auto":
        if found is None:
            raise WeightsError(
                "cannot tell whether these are RT-DETR or OpenPCDet weights; pass source=",
                path=path,
            )
        source = found
    elif found is not None and found != source:
        raise WeightsError(
            f"{found} weights{f' ({entry})' if entry else ''}, not {source}", path=path
        )
    return UpstreamState(tensors=tensors, entry=entry, source=source, path=path)
