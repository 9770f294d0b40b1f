"""Reading a KITTI ground-truth label folder and a result folder, frame by frame.

Frames are the ``<id>.txt`` files of the label folder (sorted), or the ids of a split file
(one id per line). A frame without a result file counts as a frame without detections; how
many there were is reported once (``LoadedFrames.missing_results``), not per frame.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cod_eval.kitti_format import (
    FileKind,
    KittiFormatError,
    KittiObjects,
    parse_kitti_files,
    read_text,
)

__all__ = ["LoadedFrames", "list_frame_ids", "load_kitti_dirs", "read_split", "resolve_result_dir"]


class NoResultsWarning(UserWarning):
    """The result folder holds no result files: every frame counts as undetected."""


@dataclass(kw_only=True)
class LoadedFrames:
    """Ground truth and results of the same frames, in the same order."""

    frame_ids: list[str]
    gt: list[KittiObjects]
    dt: list[KittiObjects]
    missing_results: list[str] = field(default_factory=list)
    messages: list[str] = field(default_factory=list)


def read_split(path: str | Path) -> list[str]:
    """Frame ids of a split file: one id per line, blank lines and ``#`` comments skipped."""
    path = Path(path)
    if not path.is_file():
        raise KittiFormatError(f"{path}: split file not found")
    ids = []
    for line in read_text(path).splitlines():
        token = line.split("#", 1)[0].strip()
        if token:
            if len(token.split()) != 1:
                raise KittiFormatError(f"{path}: expected one frame id per line, got {line!r}")
            ids.append(token)
    if not ids:
        raise KittiFormatError(f"{path}: split file lists no frames")
    return ids


def list_frame_ids(gt_dir: str | Path) -> list[str]:
    """The frame ids (file stems) of all ``*.txt`` files in ``gt_dir``, sorted."""
    gt_dir = Path(gt_dir)
    if not gt_dir.is_dir():
        raise KittiFormatError(f"{gt_dir}: ground-truth label folder not found")
    ids = sorted(p.stem for p in gt_dir.glob("*.txt"))
    if not ids:
        raise KittiFormatError(f"{gt_dir}: no label files (*.txt) in the ground-truth folder")
    return ids


def resolve_result_dir(result_dir: str | Path) -> Path:
    """The folder that holds the result ``.txt`` files: ``result_dir`` or its ``data/``."""
    result_dir = Path(result_dir)
    if not result_dir.is_dir():
        raise KittiFormatError(f"{result_dir}: result folder not found")
    data = result_dir / "data"
    if data.is_dir() and not any(result_dir.glob("*.txt")):
        return data
    return result_dir


def _label_path(gt_dir: Path, frame_id: str) -> Path:
    path = gt_dir / f"{frame_id}.txt"
    if not path.is_file() and frame_id.isdigit():
        padded = gt_dir / f"{int(frame_id):06d}.txt"
        if padded.is_file():
            return padded
    return path


def _read_label(gt_dir: Path, frame_id: str) -> tuple[Path, str]:
    path = gt_dir / f"{frame_id}.txt"
    try:
        return path, read_text(path)
    except FileNotFoundError:
        path = _label_path(gt_dir, frame_id)
        if not path.is_file():
            raise KittiFormatError(f"{path}: label file of frame {frame_id!r} not found") from None
        return path, read_text(path)


def _objects(
    stems: list[str], paths: list[str], texts: list[str], kind: FileKind
) -> list[KittiObjects]:
    names, values, counts = parse_kitti_files(list(zip(paths, texts)), kind=kind)
    ends = np.cumsum(counts)
    starts = ends - counts
    return [
        KittiObjects.from_columns(stem, names[a:b], values[a:b], kind=kind, source=path)
        for stem, path, a, b in zip(stems, paths, starts.tolist(), ends.tolist())
    ]


def load_kitti_dirs(
    gt_dir: str | Path,
    result_dir: str | Path,
    *,
    split: str | Path | None = None,
    on_frame: Callable[[int, int], None] | None = None,
) -> LoadedFrames:
    """Read ground truth and results of all frames (or those of ``split``).

    ``on_frame(i, n)`` is called after each frame is read (for progress bars). Raises
    :class:`KittiFormatError` for a missing label file or a malformed line. Warns with
    :class:`NoResultsWarning` if the result folder holds no ``.txt`` file at all.
    """
    gt_dir = Path(gt_dir)
    frame_ids = read_split(split) if split is not None else list_frame_ids(gt_dir)
    if not gt_dir.is_dir():
        raise KittiFormatError(f"{gt_dir}: ground-truth label folder not found")
    res_dir = resolve_result_dir(result_dir)
    result_files = {name for name in os.listdir(res_dir) if name.endswith(".txt")}
    messages = []
    if not result_files:
        message = (
            f"{res_dir}: no result files (*.txt); every frame counts as without detections, "
            "so every AP is 0"
        )
        warnings.warn(message, NoResultsWarning, stacklevel=2)
        messages.append(message)
    n = len(frame_ids)
    stems, gt_paths, gt_texts = [], [], []
    dt_stems, dt_paths, dt_texts = [], [], []
    for i, frame_id in enumerate(frame_ids):
        label_path, text = _read_label(gt_dir, frame_id)
        stem = label_path.stem
        stems.append(stem)
        gt_paths.append(str(label_path))
        gt_texts.append(text)
        if f"{stem}.txt" in result_files:
            result_path = res_dir / f"{stem}.txt"
            dt_stems.append(stem)
            dt_paths.append(str(result_path))
            dt_texts.append(read_text(result_path))
        if on_frame is not None:
            on_frame(i + 1, n)
    gt = _objects(stems, gt_paths, gt_texts, "label")
    found = dict(zip(dt_stems, _objects(dt_stems, dt_paths, dt_texts, "result")))
    dt = [found.get(stem) or KittiObjects.empty(stem, with_score=True) for stem in stems]
    missing = [stem for stem in stems if stem not in found]
    if missing and len(missing) < n:
        messages.append(
            f"{len(missing)} of {n} frames have no result file in {res_dir} "
            "and count as frames without detections"
        )
    return LoadedFrames(frame_ids=stems, gt=gt, dt=dt, missing_results=missing, messages=messages)
