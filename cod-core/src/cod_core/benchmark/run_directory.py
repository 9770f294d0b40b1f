"""A benchmark run directory: one marker file per finished stage, written last and atomically.

Layout::

    RUN/stages/<stage>.json     the marker: when the stage finished, how long it took, what it made
    RUN/...                     the artefacts the stages write (train/, predict/, eval/, report.*)

A stage's artefacts are complete when, and only when, its marker exists: the marker is the
last file a stage writes (temp file + rename), so an interrupted stage (Ctrl-C, a crash) has no
marker and is run again by the next ``cod run`` with the same ``--out``, while every stage that
finished keeps its artefacts and is skipped.
"""

from __future__ import annotations

import json
import os
import tempfile
import time
from pathlib import Path
from typing import Any

STAGES: tuple[str, ...] = ("data", "train", "predict", "evaluate", "report")

#: entries of a KITTI or DAIR-V2X-I root, or of a prediction folder: no run folder holds them
_NOT_A_RUN = ("training", "testing", "ImageSets", "velodyne", "label_2", "image_2", "calib",
              "data_info.json", "split_data.json", "data", "meta.json")  # fmt: skip


def check_run_folder(out: Path) -> None:
    """Refuse ``out`` as a run folder when it is a file, or holds a dataset's or a
    prediction's entries (``--out`` at a dataset root wrote a run into it)."""
    from cod_core.errors import CodInputError

    if out.exists() and not out.is_dir():
        raise CodInputError("is not a folder (a run folder is one)", path=out)
    found = [name for name in _NOT_A_RUN if (out / name).exists()]
    if found:
        raise CodInputError(
            f"holds {', '.join(found[:3])}: a dataset or results, not a run folder; use another"
            " --out",
            path=out,
        )


def atomic_write_bytes(path: Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` through a temp file in the same folder and a rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def atomic_write_text(path: Path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: Path, payload: Any) -> Path:
    """``payload`` as indented JSON, atomically."""
    return atomic_write_text(path, json.dumps(payload, indent=2, sort_keys=False) + "\n")


class RunDirectory:
    """The folder of one ``cod run`` and its stage markers.

    Args:
        root: the run folder (``--out``); created on first use.
    """

    def __init__(self, *, root: Path) -> None:
        self.root = Path(root)

    @property
    def markers(self) -> Path:
        return self.root / "stages"

    def marker_path(self, stage: str) -> Path:
        return self.markers / f"{stage}.json"

    def is_done(self, stage: str) -> bool:
        """Whether ``stage`` finished (its marker exists and is readable JSON)."""
        return self.read_marker(stage) is not None

    def read_marker(self, stage: str) -> dict[str, Any] | None:
        """The stage's marker, or None when it did not finish (a damaged marker counts as not done)."""
        path = self.marker_path(stage)
        if not path.is_file():
            return None
        try:
            marker = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return None
        return marker if isinstance(marker, dict) else None

    def mark_done(
        self,
        stage: str,
        *,
        seconds: float,
        outputs: dict[str, Any],
        pooled_with: list[str] | None = None,
    ) -> dict[str, Any]:
        """Write the stage's marker (call after every artefact of the stage is on disk);
        ``pooled_with``: the runs (this one included) whose stage ran as one pool (``seconds``
        is then the pool's)."""
        marker = {
            "stage": stage,
            "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "seconds": round(float(seconds), 3),
            "outputs": outputs,
            **({"pooled_with": list(pooled_with)} if pooled_with else {}),
        }
        atomic_write_json(self.marker_path(stage), marker)
        return marker

    def earlier_seconds(self, stage: str) -> float:
        """Seconds spent on ``stage`` in earlier sessions that were interrupted (see
        :meth:`add_earlier_seconds`); 0 when none."""
        try:
            spent = json.loads((self.markers / f"{stage}.partial.json").read_text("utf-8"))
            return float(spent["seconds"])
        except (OSError, ValueError, KeyError, TypeError):
            return 0.0

    def add_earlier_seconds(self, stage: str, seconds: float) -> None:
        """Count ``seconds`` of an interrupted session of ``stage``: its marker, when it
        finishes, holds the time of every session (before, a resumed stage reported its last
        session's only)."""
        total = self.earlier_seconds(stage) + float(seconds)
        atomic_write_json(self.markers / f"{stage}.partial.json", {"seconds": round(total, 3)})

    def invalidate_from(self, stage: str) -> list[str]:
        """Remove the markers of ``stage`` and every later stage; returns the removed names."""
        removed = []
        for name in STAGES[STAGES.index(stage) :]:
            path = self.marker_path(name)
            if path.is_file():
                path.unlink()
                removed.append(name)
        return removed

    def report_artefacts(self, *, plots: list[str], gallery: list[str]) -> dict[str, Any]:
        """The report stage's artefacts as paths under the current root.

        A marker records the paths of the working directory and folder its stage ran in, so a
        run folder moved or copied elsewhere, or a second ``cod run`` from another directory,
        finds its files by their names (``plots``, ``gallery``: the recorded files; only their
        names are used). The ``report.md``/``report.json`` written before a move still name
        the folder they were written in.
        """
        return {
            "report_md": str(self.root / "report.md"),
            "report_json": str(self.root / "report.json"),
            "run directory": str(self.root),
            "precision-recall plots": [str(self.root / "plots" / Path(p).name) for p in plots],
            "gallery": [str(self.root / "gallery" / Path(p).name) for p in gallery],
            "scores": str(self.root / "eval"),
            "predictions": str(self.root / "predict"),
            "checkpoints": str(self.root / "train"),
        }

    def stage_seconds(self) -> dict[str, float]:
        """Wall seconds of every finished stage, in stage order."""
        out = {}
        for name in STAGES:
            marker = self.read_marker(name)
            if marker is not None:
                out[name] = float(marker.get("seconds", 0.0))
        return out
