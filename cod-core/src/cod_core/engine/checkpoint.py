"""Checkpoints: one file with everything a run needs to continue or to predict.

A checkpoint holds ``format``/``format_version``, the resolved ``config``, the model's
``identity`` (kind, detector, preset, class list, overrides), ``model`` weights, ``optimizer``,
``scheduler``, ``ema``, ``scaler``, ``rng`` states (Python, numpy, torch, CUDA; rank 0's) and
``rng_ranks`` (every rank's, in rank order: each resumes its own), ``epoch``,
``epoch_step`` (batches done in that epoch), ``step``, ``best`` (metric, value, step),
``inference`` (the evaluated weights, or None), the
package ``versions`` and ``metrics`` of the last evaluation. It is written atomically
(temporary file + rename) and read with ``weights_only=True``.
"""

from __future__ import annotations

import io
import random
from collections.abc import Mapping
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from cod_core.errors import CodInputError
from cod_eval.atomic import atomic_write_bytes

__all__ = [
    "CHECKPOINT_FORMAT",
    "CheckpointError",
    "capture_rng",
    "check_identity",
    "check_resumed_optimization",
    "load_checkpoint",
    "package_versions",
    "rank_rng",
    "read_checkpoint",
    "restore_rng",
    "seed_everything",
    "write_checkpoint",
]

CHECKPOINT_FORMAT = "cod-checkpoint"
FORMAT_VERSION = 1
_DISTRIBUTIONS = ("cod-core", "cod-eval", "cod-datasets", "cod-detectors", "torch", "numpy")


class CheckpointError(CodInputError):
    """A checkpoint that cannot be used: missing, corrupt, truncated, or of another model."""


def package_versions() -> dict[str, str]:
    found = {}
    for dist in _DISTRIBUTIONS:
        try:
            found[dist] = version(dist)
        except PackageNotFoundError:
            continue
    return found


def seed_everything(seed: int) -> None:
    """Seed Python, numpy and torch (CPU and CUDA)."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def capture_rng(device: torch.device | None = None) -> dict[str, Any]:
    """The random states of Python, numpy, torch and, when ``device`` is a CUDA device, that
    device's generator (one process trains on one device), as plain lists and tensors."""
    kind, keys, pos, has_gauss, cached = np.random.get_state()
    state: dict[str, Any] = {
        "python": random.getstate(),
        "numpy": {"keys": torch.from_numpy(keys.astype(np.int64)), "pos": int(pos),
                  "has_gauss": int(has_gauss), "cached": float(cached), "kind": str(kind)},
        "torch": torch.get_rng_state(),
    }  # fmt: skip
    if device is not None and device.type == "cuda":
        state["cuda"] = torch.cuda.get_rng_state(device)
    return state


def rank_rng(checkpoint: Mapping[str, Any], *, rank: int, world: int) -> dict[str, Any]:
    """The random states a rank resumes with: its own (``rng_ranks``, saved by every rank of
    a distributed run); rank 0's (``rng``) for a checkpoint of another number of processes,
    which changes the frame order anyway, or one written before ``rng_ranks`` existed."""
    ranks = checkpoint.get("rng_ranks") or [checkpoint["rng"]]
    return ranks[rank] if len(ranks) == world else checkpoint["rng"]


def restore_rng(state: Mapping[str, Any], device: torch.device | None = None) -> None:
    """Restore :func:`capture_rng`'s states; the CUDA one onto ``device``. An older
    checkpoint's list of every visible GPU's state is restored for the GPUs visible now (a
    resume on fewer GPUs than the run saw)."""
    python = state["python"]
    random.setstate((python[0], tuple(python[1]), python[2]))
    n = state["numpy"]
    keys = n["keys"].numpy().astype(np.uint32)
    np.random.set_state((n["kind"], keys, n["pos"], n["has_gauss"], n["cached"]))
    torch.set_rng_state(state["torch"])
    cuda = state.get("cuda")
    if cuda is None or not torch.cuda.is_available():
        return
    own = device is not None and device.type == "cuda"
    if isinstance(cuda, torch.Tensor):
        if own:
            torch.cuda.set_rng_state(cuda, device)
        return
    states = list(cuda)
    if own:  # this process's GPU only (no CUDA context on the others)
        index = 0 if device.index is None else device.index
        if index < len(states):
            torch.cuda.set_rng_state(states[index], device)
        return
    for index, device_state in enumerate(states[: torch.cuda.device_count()]):
        torch.cuda.set_rng_state(device_state, index)


def write_checkpoint(path: str | Path, state: Mapping[str, Any]) -> Path:
    """Write ``state`` (plus format and versions) to ``path`` atomically."""
    payload = {"format": CHECKPOINT_FORMAT, "format_version": FORMAT_VERSION,
               "versions": package_versions(), **state}  # fmt: skip
    buffer = io.BytesIO()
    torch.save(payload, buffer)
    return atomic_write_bytes(path, buffer.getvalue())


def _cause(err: Exception) -> str:
    """The first sentence of torch's error (a truncated zip: "... failed finding central
    directory"), or its type and text where the text alone says nothing (a text file: KeyError
    '101')."""
    lines = str(err).strip().splitlines()
    # torch's weights-only refusal names its cause on a later line
    cause = [line.strip() for line in lines if line.strip().startswith("WeightsUnpickler error")]
    text = (cause or lines or [""])[0]
    first = text.split(". ")[0].rstrip(".")
    if len(first) < 12:
        return f"{type(err).__name__} {text!r}" if text else type(err).__name__
    return first if len(first) <= 160 else first[:157] + "..."


def read_checkpoint(path: str | Path) -> dict[str, Any]:
    """The checkpoint dict at ``path`` (on the CPU).

    Raises:
        CheckpointError: missing, not a regular file, corrupt or truncated, not a COD checkpoint.
    """
    path = Path(path)
    if not path.exists():
        raise CheckpointError("checkpoint not found", path=path)
    if not path.is_file():
        raise CheckpointError("checkpoint is not a regular file", path=path)
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises many types for a damaged file
        raise CheckpointError(
            f"not a readable checkpoint (corrupt, truncated, or no torch file): {_cause(err)}",
            path=path,
        ) from None
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError("not a COD checkpoint (written by cod train)", path=path)
    if state.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(
            f"checkpoint format {state.get('format_version')} (this version reads {FORMAT_VERSION})",
            path=path,
        )
    return state


#: what a resume that rebuilt another model should do instead
RESUME_HINT = (
    "; `cod train --out RUN --resume` without --config, --preset or --init reads the run's own "
    "config.toml"
)


def check_identity(
    state: Mapping[str, Any], expected: Mapping[str, Any], *, path: Path, hint: str = ""
) -> None:
    """Raise :class:`CheckpointError` if the checkpoint's model is not ``expected`` (``hint``:
    words appended to the message)."""
    found = state["identity"]
    for key in ("kind", "detector", "preset", "class_names", "overrides"):
        if found.get(key) != expected.get(key):
            raise CheckpointError(
                f"checkpoint of another model: {key} is {found.get(key)!r}, "
                f"expected {expected.get(key)!r}{hint}",
                path=path,
            )


#: the optimization settings that a checkpoint's optimizer and schedule state hold (a resume
#: restores that state, so a changed value would be recorded and not used)
RESUME_KEPT = ("lr", "weight_decay", "backbone_lr_mult", "batch_size", "schedule",
               "warmup_steps", "warmup_start_factor", "min_lr_factor")  # fmt: skip


def check_resumed_optimization(
    state: Mapping[str, Any], optimization: Mapping[str, Any], *, path: Path, total_steps: int
) -> None:
    """Raise :class:`CheckpointError` when this run's ``optimization`` changes a setting of
    :data:`RESUME_KEPT` against the checkpoint's config: torch restores the optimizer's
    learning rate and weight decay and the schedule's shape from the checkpoint, so the resumed
    run would go on with the old values while its config.toml recorded the new ones. Changing
    the step budget (``max_steps``, ``epochs``) is allowed, but not to fewer ``total_steps``
    than the checkpoint has done."""
    done = int(state.get("step", 0))
    if done > total_steps:
        raise CheckpointError(
            f"the run is at step {done} already and this budget ends at step {total_steps}: "
            "nothing to train; resume with more steps (--max-steps, or --epochs)",
            path=path,
        )
    saved = (state.get("config") or {}).get("optimization") or {}
    changed = [k for k in RESUME_KEPT if k in saved and saved[k] != optimization[k]]
    if changed:
        first = changed[0]
        more = f" (also {', '.join(changed[1:])})" if changed[1:] else ""
        raise CheckpointError(
            f"a resume goes on with the checkpoint's optimizer and schedule, but "
            f"optimization.{first} is {optimization[first]!r} here and {saved[first]!r} there"
            f"{more}; resume with the run's own settings, or start a new run",
            path=path,
        )


def load_weights(model: nn.Module, weights: Mapping[str, torch.Tensor], *, path: Path) -> None:
    """Load ``weights`` strictly; mismatches are one line naming the first offending keys."""
    own = model.state_dict()
    missing = [k for k in own if k not in weights]
    unexpected = [k for k in weights if k not in own]
    shapes = [k for k in own if k in weights and tuple(own[k].shape) != tuple(weights[k].shape)]
    if missing or unexpected or shapes:
        parts = []
        for label, keys in (("missing", missing), ("unexpected", unexpected), ("shape", shapes)):
            if keys:
                parts.append(f"{len(keys)} {label} ({', '.join(keys[:3])})")
        raise CheckpointError(f"weights do not fit the model: {'; '.join(parts)}", path=path)
    from cod_core.engine.divergence import non_finite_tensors

    bad = non_finite_tensors(weights)
    if bad:
        raise CheckpointError(f"{len(bad)} weight tensors are not finite ({', '.join(bad[:3])}):"
                              " the training diverged; use a checkpoint from before", path=path)  # fmt: skip
    model.load_state_dict(weights)


def evaluated_weights(state: dict[str, Any], *, use_ema: bool = True) -> dict[str, Any]:
    """The state dict a checkpoint is evaluated and predicted with: ``inference`` (EMA and
    precise BatchNorm applied, when written at an evaluation), else the EMA weights, else the
    training weights; with ``use_ema=False`` always the training weights."""
    if use_ema and state.get("inference"):
        return state["inference"]
    if use_ema and state.get("ema"):
        return state["ema"]["module"]
    return state["model"]


def load_checkpoint(
    path: str | Path, *, expected: Mapping[str, Any] | None = None, use_ema: bool = True
) -> tuple[nn.Module, dict[str, Any]]:
    """``(model, config)`` of a checkpoint: the model rebuilt from the checkpoint's config, with
    its evaluated weights (``inference``: EMA and precise BatchNorm applied, when the checkpoint
    was written at an evaluation), else its EMA weights, else its training weights; with
    ``use_ema=False`` always the training weights. In eval mode.

    ``expected``: a model identity (:func:`~cod_core.engine.models.model_identity`) the
    checkpoint must have.
    """
    from cod_core.engine.models import build_model

    path = Path(path)
    state = read_checkpoint(path)
    if expected is not None:
        check_identity(state, expected, path=path)
    model = build_model(state["config"])
    load_weights(model, evaluated_weights(state, use_ema=use_ema), path=path)
    return model.eval(), state["config"]
