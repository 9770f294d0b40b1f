"""Publishing a prediction: its staged folders and meta.json moved into the output folder.

A prediction writes ``data/``, ``image_only/``, ``label_2/`` and ``meta.json`` into a hidden
staging folder ``OUT/.predict-*`` and then moves them into ``OUT`` one rename each. Renames
of three folders are not one atomic step, so the move is journaled:

1. ``OUT/.publish.json`` names the staging folder (written atomically) before the first
   rename;
2. each earlier folder is moved into the staging folder (``old-data``, ...; also one the new
   results lack, such as ``label_2/`` of a split without labels) and the new one into its place; meta.json comes last over earlier results (an interrupted publish never
   pairs a new meta.json with old results) and first into a folder without results (so that
   one cut short is recognized as a prediction's by
   :func:`~cod_core.engine.result_files.check_results_folder`);
3. the journal is removed, then the staging folder with the earlier results.

A publish that stops between two renames (a crash, a kill, a full disk) leaves the journal
and the staging folder. The next prediction into ``OUT`` first finishes it
(:func:`finish_interrupted_publish`): it moves what is still staged, so the folder holds the
new results whole, and nothing of the earlier results is deleted before that.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
from collections.abc import Iterator, Sequence
from pathlib import Path

from cod_core.engine.result_files import RESULT_FOLDERS, holds_prediction
from cod_core.errors import CodInputError
from cod_eval.atomic import atomic_write_text
from cod_eval.kitti_dirs import PUBLISH_JOURNAL

__all__ = ["JOURNAL", "STAGING_PREFIX", "clean_stale_staging", "finish_interrupted_publish",
           "holding", "publish"]  # fmt: skip

STAGING_PREFIX = ".predict-"
JOURNAL = PUBLISH_JOURNAL  # cod-eval refuses a result folder that holds it
LOCK = ".predict.lock"


@contextlib.contextmanager
def holding(
    out_dirs: Sequence[Path], *, lock: str = LOCK, writer: str = "prediction"
) -> Iterator[None]:
    """Hold each folder's ``lock`` file (an advisory ``flock``) while ``writer`` writes: a
    second prediction into the same folder would delete the first one's staging folder as
    stale, and the first would publish part of its frames (two trainings would write one
    checkpoint). The second one fails at once."""
    try:
        import fcntl
    except ImportError:  # no flock (Windows): one prediction per folder is the user's care
        yield
        return
    held: list[int] = []
    folders = list(dict.fromkeys(out_dirs))  # a folder twice: one lock (flock is per open)
    created = [d for d in folders if not d.exists()]
    try:
        for out_dir in folders:
            out_dir.mkdir(parents=True, exist_ok=True)
            fd = os.open(out_dir / lock, os.O_RDWR | os.O_CREAT, 0o644)
            held.append(fd)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                raise CodInputError(
                    f"another {writer} is writing into this folder now; wait for it to end, "
                    "or use another --out",
                    path=out_dir,
                ) from None
        yield
    finally:
        for fd in held:
            os.close(fd)  # closing releases the lock
        for out_dir in created:  # a writer that failed before writing leaves no folder behind
            if out_dir.is_dir() and os.listdir(out_dir) == [lock]:
                (out_dir / lock).unlink(missing_ok=True)
                out_dir.rmdir()


def clean_stale_staging(out_dir: Path) -> None:
    """Finish an interrupted publish, then remove the staging folders of stopped predictions."""
    finish_interrupted_publish(out_dir)
    for stale in out_dir.glob(f"{STAGING_PREFIX}*"):
        if stale.is_dir():
            shutil.rmtree(stale, ignore_errors=True)


def _move_staged(staging: Path, out_dir: Path, *, meta_first: bool, brings: Sequence[str]) -> None:
    """Move what is still in ``staging`` into ``out_dir`` (each step done at most once, so a
    second call after an interruption goes on where the first stopped). ``brings``: the result
    folders this publish has; an earlier one it lacks (``label_2/`` of a split without labels,
    ``image_only/`` of another method) is moved out too, never left beside the new results."""
    meta = staging / "meta.json"
    if meta_first and meta.exists():
        meta.replace(out_dir / "meta.json")
    for name in RESULT_FOLDERS:
        new, old, trash = staging / name, out_dir / name, staging / f"old-{name}"
        if name in brings and not new.is_dir():
            continue  # moved in already
        if old.exists():
            if trash.exists():
                raise CodInputError(
                    f"cannot finish the interrupted publish of {staging.name}: both {name}/ and "
                    f"its earlier copy are there; delete {out_dir / JOURNAL} and predict again",
                    path=out_dir,
                )
            old.rename(trash)
        if name in brings:
            new.rename(old)
    if meta.exists():
        meta.replace(out_dir / "meta.json")


def publish(staging: Path, out_dir: Path) -> None:
    """Move the staged folders and meta.json into ``out_dir``, replacing earlier results
    (journaled: see the module docstring)."""
    journal = out_dir / JOURNAL
    meta_first = not holds_prediction(out_dir)
    brings = [name for name in RESULT_FOLDERS if (staging / name).is_dir()]
    record = {"staging": staging.name, "meta_first": meta_first, "brings": brings}
    atomic_write_text(journal, json.dumps(record))
    _move_staged(staging, out_dir, meta_first=meta_first, brings=brings)
    journal.unlink()


def finish_interrupted_publish(out_dir: Path) -> bool:
    """Complete the publish that ``out_dir/.publish.json`` records, if any; True when there
    was one. A journal whose staging folder is gone (the publish had finished) is removed."""
    journal = out_dir / JOURNAL
    if not journal.exists():
        return False
    try:
        record = json.loads(journal.read_text(encoding="utf-8"))
        name, meta_first = str(record["staging"]), bool(record["meta_first"])
        brings = [str(b) for b in record["brings"]]
    except (OSError, ValueError, KeyError, TypeError):
        raise CodInputError(
            "unreadable journal of an interrupted publish; delete it and predict again",
            path=journal,
        ) from None
    staging = out_dir / name
    if not name.startswith(STAGING_PREFIX) or "/" in name:
        raise CodInputError(f"journal names {name!r}, no staging folder", path=journal)
    if staging.is_dir():
        _move_staged(staging, out_dir, meta_first=meta_first, brings=brings)
    journal.unlink()
    return True
