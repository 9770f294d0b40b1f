"""Progress bars with ETA for the stages of ``cod run`` (rich, on stderr).

The trainings run in child processes; their bars follow the step counter of each engine log
(``log.jsonl``, the last line's ``step``), read by the parent while it waits.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)


def _columns():
    return (
        TextColumn("{task.description:<24}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
    )


@contextmanager
def frame_progress(description: str, total: int) -> Iterator[Callable[[int, int], None]]:
    """A bar; yields ``update(done, total)``."""
    with Progress(*_columns(), console=Console(stderr=True), transient=False) as bar:
        task = bar.add_task(description, total=total)
        yield lambda done, _total=total: bar.update(task, completed=done)


def last_step(log: Path) -> int:
    """The ``step`` of the last readable line of an engine log (0 before the first)."""
    if not log.is_file():
        return 0
    try:
        with log.open("rb") as handle:
            handle.seek(0, 2)
            size = handle.tell()
            handle.seek(max(0, size - 4096))
            lines = handle.read().decode("utf-8", "replace").splitlines()
    except OSError:
        return 0
    for line in reversed(lines):
        try:
            entry = json.loads(line)
        except ValueError:
            continue
        if isinstance(entry, dict) and isinstance(entry.get("step"), int | float):
            return int(entry["step"])
    return 0


class JobProgress:
    """One bar per training (steps from its log), or one bar counting finished files."""

    def __init__(
        self, logs: Mapping[str, tuple[Path, int]], *, done_files: Sequence[Path] = ()
    ) -> None:
        self.logs = dict(logs)
        self.done_files = list(done_files)
        self.progress = Progress(*_columns(), console=Console(stderr=True))
        self.tasks: dict[str, int] = {}

    @classmethod
    def counting(cls, total: int, done_files: Sequence[Path]) -> JobProgress:
        """A single bar "predict" over ``total`` jobs, each done when its file exists."""
        if total != len(done_files):
            raise ValueError(f"{total} jobs but {len(done_files)} done files")
        return cls({}, done_files=done_files)

    def __enter__(self) -> JobProgress:
        self.progress.__enter__()
        for name, (_log, total) in self.logs.items():
            self.tasks[name] = self.progress.add_task(f"train {name}", total=max(total, 1))
        if self.done_files:
            self.tasks["_files"] = self.progress.add_task("predict", total=len(self.done_files))
        return self

    def update(self, state: Mapping[str, str]) -> None:
        for name, (log, total) in self.logs.items():
            step = total if state.get(name) == "done" else min(last_step(log), total)
            self.progress.update(self.tasks[name], completed=step)
        if self.done_files:
            done = sum(1 for f in self.done_files if f.is_file())
            self.progress.update(self.tasks["_files"], completed=done)

    def __exit__(self, *exc) -> None:
        self.progress.__exit__(*exc)
