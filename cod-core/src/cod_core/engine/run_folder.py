"""A training's run folder: what ``cod train --out DIR`` may write into, and its config.toml.

A training writes ``DIR/config.toml`` (the resolved config, read back by ``--resume``),
``DIR/log.jsonl`` and ``DIR/checkpoints/``. A new training (not ``--resume``) replaces the
config.toml and log.jsonl of a run that stopped before its first checkpoint, but never files
of those names that no training wrote: a user's own config kept in the run folder (``cod train
--config runs/x/config.toml --out runs/x``) would lose its comments and its ``base``, and a
log of something else would be deleted.
"""

from __future__ import annotations

import json
import os
import tomllib
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cod_core.engine.config import dump_toml
from cod_core.engine.publish import holding
from cod_core.errors import CodInputError
from cod_eval.atomic import atomic_write_text

__all__ = [
    "CONFIG_HEADER",
    "TrainResult",
    "check_run_folder",
    "holding_run",
    "replacing_unfinished_run",
    "write_run_config",
]

CONFIG_HEADER = (
    "# the resolved config of this run, written by cod train (cod train --resume reads it)\n"
)


@dataclass(kw_only=True)
class TrainResult:
    """What :func:`~cod_core.engine.trainer.train` leaves: checkpoint paths, the evaluations,
    whether it was stopped."""

    last_checkpoint: Path
    best_checkpoint: Path | None
    history: list[dict[str, Any]] = field(default_factory=list)
    steps: int = 0
    interrupted: bool = False
    #: one line per ``model.init`` spec: what was loaded, and every exception
    init_summaries: list[str] = field(default_factory=list)


#: the tables of a resolved config (a user's config names a base and sets a few keys)
_RESOLVED_TABLES = ("model", "data", "optimization", "runtime", "eval")


def _written_by_a_training(config_toml: Path) -> bool:
    """Whether ``config_toml`` is a resolved config a training wrote: with the header, or (from
    before the header) a TOML file with every table of a resolved config and no ``base`` beside
    a training's log (``cod train --print-config > config.toml`` gives such a file too, and a
    user may have added comments to it)."""
    try:
        text = config_toml.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        return False
    if text.startswith(CONFIG_HEADER):
        return True
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError:
        return False
    resolved = "base" not in data and all(isinstance(data.get(t), dict) for t in _RESOLVED_TABLES)
    log = config_toml.parent / "log.jsonl"
    return resolved and log.is_file() and _log_of_a_training(log)


def _log_of_a_training(log: Path) -> bool:
    """Whether ``log`` reads as a training's log.jsonl (its first line a JSON object with a
    ``type``) or is empty."""
    try:
        with log.open(encoding="utf-8") as handle:
            first = handle.readline()
    except (OSError, UnicodeDecodeError):
        return False
    if not first.strip():
        return True
    try:
        record = json.loads(first)
    except ValueError:
        return False
    return isinstance(record, dict) and "type" in record


def check_run_folder(out_dir: Path, *, resume: bool) -> None:
    """Refuse ``out_dir`` as a training's run folder: a file, a run already there when not
    ``resume``, or (not ``resume``) a config.toml or log.jsonl that no training wrote."""
    if out_dir.exists() and not out_dir.is_dir():
        raise CodInputError("is not a folder (a training's run folder is one)", path=out_dir)
    if resume:
        if not (out_dir / "checkpoints" / "last.pt").exists():
            raise CodInputError("holds no checkpoints/last.pt to resume: start the training "
                                "without --resume", path=out_dir)  # fmt: skip
        return
    if (out_dir / "checkpoints" / "last.pt").exists():
        raise CodInputError("already holds a run (checkpoints/last.pt): resume it or use another "
                            "folder", path=out_dir)  # fmt: skip
    config_toml, log = out_dir / "config.toml", out_dir / "log.jsonl"
    if config_toml.exists() and not _written_by_a_training(config_toml):
        raise CodInputError(
            "is a config that no training wrote; a training writes its resolved config here, "
            "so keep your config elsewhere or use another --out",
            path=config_toml,
        )
    if log.exists() and not _log_of_a_training(log):
        raise CodInputError(
            "is no training's log, and a new training replaces log.jsonl: use another --out",
            path=log,
        )


@contextmanager
def holding_run(out_dir: Path) -> Iterator[None]:
    """Hold ``out_dir/.train.lock`` for the training (on rank 0, the process that writes): a
    second ``cod train --out DIR`` started beside it fails at once instead of both writing
    ``checkpoints/last.pt``."""
    if int(os.environ.get("RANK", "0")) != 0:
        yield
        return
    with holding([out_dir], lock=".train.lock", writer="training"):
        yield


@contextmanager
def replacing_unfinished_run(out_dir: Path, *, enabled: bool) -> Iterator[None]:
    """Set the log of a run that stopped before its first checkpoint (checked by
    :func:`check_run_folder`) aside while a new training is set up, and remove it once the
    setup succeeded; a setup that fails (a bad split, say) puts it back."""
    log, aside = out_dir / "log.jsonl", out_dir / ".log.jsonl.unfinished"
    moved = enabled and log.exists()
    if moved:
        os.replace(log, aside)
    try:
        yield
    except BaseException:
        if moved:
            os.replace(aside, log)
        raise
    if moved:
        aside.unlink(missing_ok=True)


def write_run_config(out_dir: Path, config: Mapping[str, Any]) -> Path:
    """Write ``out_dir/config.toml`` atomically: :data:`CONFIG_HEADER` and ``config``."""
    return atomic_write_text(out_dir / "config.toml", CONFIG_HEADER + dump_toml(config))
