"""The rich progress bar of training and prediction, and the JSONL run log."""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any

from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

__all__ = ["FrameRate", "RunLog", "progress_bar"]


def progress_bar(enabled: bool) -> Progress:
    """A bar with the task's description, count, elapsed time, ETA and a free ``info`` field
    (losses, frames/s); disabled bars draw nothing."""
    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TextColumn("eta"),
        TimeRemainingColumn(),
        TextColumn("{task.fields[info]}"),
        disable=not enabled,
        transient=False,
    )


def _clean(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    return value


class RunLog:
    """Appends one JSON object per line to ``path`` (flushed each line); a no-op when disabled
    (ranks other than 0)."""

    def __init__(self, path: Path, *, enabled: bool = True) -> None:
        self.path = path
        self.enabled = enabled
        if enabled:
            path.parent.mkdir(parents=True, exist_ok=True)

    def write(self, record: dict[str, Any]) -> None:
        if not self.enabled:
            return
        with self.path.open("a", encoding="utf-8") as handle:
            handle.write(json.dumps(_clean(record), sort_keys=False) + "\n")


class FrameRate:
    """Training throughput: frames per second over the steps since the last :meth:`read`
    (``frames_per_step``: the global batch, every rank's frames)."""

    def __init__(self, *, step: int, frames_per_step: int) -> None:
        self.frames_per_step = frames_per_step
        self._time, self._step = time.perf_counter(), step

    def read(self, step: int) -> float:
        now = time.perf_counter()
        rate = (step - self._step) * self.frames_per_step / max(now - self._time, 1e-9)
        self._time, self._step = now, step
        return rate
