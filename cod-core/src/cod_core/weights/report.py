"""What a load of upstream weights did: :class:`LoadReport` and the error it raises."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from cod_core.errors import CodInputError

__all__ = ["LoadReport", "ShapeMismatch", "WeightsError"]


class WeightsError(CodInputError):
    """Weights that cannot be loaded: a missing or corrupt file, not a checkpoint, a checkpoint
    of another kind of model, an unknown ``--init`` spec. The message is one line."""


@dataclass(frozen=True, kw_only=True)
class ShapeMismatch:
    """A tensor present on both sides whose shapes differ (after any layout conversion)."""

    key: str  #: our state-dict key
    upstream_key: str  #: the checkpoint's key
    upstream_shape: tuple[int, ...]
    model_shape: tuple[int, ...]

    def __str__(self) -> str:
        return (
            f"{self.key} <- {self.upstream_key}: checkpoint {list(self.upstream_shape)}, "
            f"model {list(self.model_shape)}"
        )


def _listing(keys: list[str], limit: int = 4) -> str:
    if not keys:
        return "none"
    shown = ", ".join(keys[:limit])
    return f"{len(keys)} ({shown}{', …' if len(keys) > limit else ''})"


@dataclass(kw_only=True)
class LoadReport:
    """The outcome of :func:`~cod_core.weights.load_upstream_weights`.

    Keys are our state-dict keys relative to ``target`` (``missing``, ``loaded``,
    ``reinitialized``) or the checkpoint's keys (``unexpected``, ``ignored``).

    Attributes:
        path: the checkpoint file, or ``"<state dict>"``.
        source: ``"rtdetr"`` or ``"openpcdet"``.
        checkpoint_kind: what the checkpoint holds (``"RT-DETR full model"``, ``"PResNet
            backbone"``, ``"OpenPCDet pointpillars"``, ...).
        entry: where in the file the weights were (``"ema.module"``, ``"model_state"``, ...).
        target: the module loaded into (``"image_head"``, ``"image_head.backbone"``, ...).
        loaded: our keys that received a checkpoint tensor.
        missing: our keys the checkpoint has no tensor for (kept as they were).
        unexpected: checkpoint keys no key of ours maps to.
        shape_mismatched: tensors on both sides with different shapes (kept as they were).
        reinitialized: class-head keys not loaded because the class count differs (kept at
            the model's initialization).
        class_counts: ``(checkpoint, model)`` class counts when they differ, else None.
        ignored: checkpoint keys with no counterpart by design (OpenPCDet's ``global_step``).
        notes: what else was done (layout conversion, upstream-compatible mode, ...).
        model_overrides: options to merge into the run config's ``model.overrides`` so that a
            model rebuilt from the config computes the same (RT-DETR's upstream-compatible
            mode); empty when none are needed.
    """

    path: str
    source: str
    checkpoint_kind: str
    entry: str
    target: str
    loaded: list[str] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)
    unexpected: list[str] = field(default_factory=list)
    shape_mismatched: list[ShapeMismatch] = field(default_factory=list)
    reinitialized: list[str] = field(default_factory=list)
    class_counts: tuple[int | None, int] | None = None
    ignored: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    model_overrides: dict[str, Any] = field(default_factory=dict)

    @property
    def complete(self) -> bool:
        """Every tensor of the target loaded or, for the class head, re-initialized on purpose;
        nothing of the checkpoint left over."""
        return not (self.missing or self.unexpected or self.shape_mismatched)

    def as_dict(self) -> dict[str, Any]:
        """The report as JSON-serializable data (for a log line)."""
        data = {name: getattr(self, name) for name in self.__dataclass_fields__}
        data["shape_mismatched"] = [
            {
                "key": m.key,
                "upstream_key": m.upstream_key,
                "upstream_shape": list(m.upstream_shape),
                "model_shape": list(m.model_shape),
            }
            for m in self.shape_mismatched
        ]
        data["class_counts"] = None if self.class_counts is None else list(self.class_counts)
        data["complete"] = self.complete
        return data

    def summary(self) -> str:
        """One paragraph for a log: what was loaded from where, and every exception."""
        total = len(self.loaded) + len(self.missing) + len(self.reinitialized)
        total += len(self.shape_mismatched)
        where = f"{self.path} [{self.entry}]" if self.entry else self.path
        parts = [
            f"Loaded {len(self.loaded)} of {total} tensors of {self.target} from {where} "
            f"({self.checkpoint_kind})."
        ]
        if self.reinitialized:
            counts = ""
            if self.class_counts is not None:
                found, ours = self.class_counts
                theirs = "another number of" if found is None else str(found)
                counts = f": the checkpoint has {theirs} classes, the model {ours}"
            parts.append(
                f"Class head re-initialized{counts}; {len(self.reinitialized)} tensors kept at "
                f"the model's initialization ({', '.join(self.reinitialized[:3])}"
                f"{', …' if len(self.reinitialized) > 3 else ''})."
            )
        parts.append(f"Missing: {_listing(self.missing)}.")
        parts.append(f"Unexpected: {_listing(self.unexpected)}.")
        mismatched = [str(m) for m in self.shape_mismatched]
        parts.append(f"Shape-mismatched: {_listing(mismatched, limit=2)}.")
        if self.ignored:
            parts.append(f"Ignored (upstream only): {', '.join(self.ignored)}.")
        parts.extend(self.notes)
        return " ".join(parts)
