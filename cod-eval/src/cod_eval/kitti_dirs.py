"""Reading a KITTI ground-truth label folder and a result folder, frame by frame.

Frames are the ``<id>.txt`` files of the label folder (sorted), or the ids of a split file
(one id per line). A frame without a result file counts as a frame without detections; how
many there were is reported once (``LoadedFrames.missing_results``), not per frame.

Layouts that would let a frame count twice or files be ignored are errors naming the folder:
two files naming one frame (``3.txt`` beside ``000003.txt``), and result files both in the
result folder and in its ``data/``. Lines whose type is no KITTI type (``Cars``) match no
class; they are reported (one message per folder, with their counts), not dropped silently.
"""

from __future__ import annotations

import errno
import os
import stat
import warnings
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cod_eval.kitti_classes import DAIR_V2X_TYPES, KITTI_TYPES
from cod_eval.kitti_columns import FileKind, KittiFormatError
from cod_eval.kitti_objects import KittiObjects
from cod_eval.kitti_reader import parse_kitti_files, read_text

__all__ = ["LoadedFrames", "list_frame_ids", "load_kitti_dirs", "read_split", "resolve_result_dir"]


class NoResultsWarning(UserWarning):
    """No frame has a result file (none in the folder, or none naming a ground-truth
    frame): every frame counts as undetected and every AP is 0."""


@dataclass(kw_only=True)
class LoadedFrames:
    """Ground truth and results of the same frames, in the same order."""

    frame_ids: list[str]
    gt: list[KittiObjects]
    dt: list[KittiObjects]
    missing_results: list[str] = field(default_factory=list)
    messages: list[str] = field(default_factory=list)


def read_split(path: str | Path) -> list[str]:
    """Frame ids of a split file: one id per line, blank lines and ``#`` comments skipped.

    A frame listed twice is an error (it would count its ground truth twice).
    """
    path = Path(path)
    if not path.exists() and not path.is_symlink():
        raise KittiFormatError(f"{path}: split file not found")
    ids: list[str] = []
    first_line: dict[str, int] = {}
    for line_no, line in enumerate(read_text(path).splitlines(), start=1):
        token = line.split("#", 1)[0].strip()
        if not token:
            continue
        if len(token.split()) != 1:
            raise KittiFormatError(
                f"{path}:{line_no}: expected one frame id per line, got {line!r}"
            )
        if token in first_line:
            raise KittiFormatError(
                f"{path}:{line_no}: frame {token!r} is listed twice (first on line "
                f"{first_line[token]}); it would count twice"
            )
        first_line[token] = line_no
        ids.append(token)
    if not ids:
        raise KittiFormatError(f"{path}: split file lists no frames")
    return ids


def _folder(path: Path, what: str) -> Path:
    """``path`` if it is a folder, else a :class:`KittiFormatError` saying what it is."""
    try:
        if stat.S_ISDIR(path.stat().st_mode):
            return path
        problem = "is not a folder"
    except FileNotFoundError:
        problem = "is a dangling symbolic link" if path.is_symlink() else "not found"
    except OSError as err:
        problem = "is a symbolic link loop" if err.errno == errno.ELOOP else err.strerror
    raise KittiFormatError(f"{path}: {what} {problem}")


def list_frame_ids(gt_dir: str | Path) -> list[str]:
    """The frame ids (file stems) of all ``*.txt`` files in ``gt_dir``, sorted."""
    gt_dir = _folder(Path(gt_dir), "ground-truth label folder")
    names = _txt_names(gt_dir)
    if not names:
        raise KittiFormatError(f"{gt_dir}: no label files (*.txt) in the ground-truth folder")
    _check_one_file_per_frame(gt_dir, names)
    return sorted(name[: -len(".txt")] for name in names)


def _txt_names(folder: Path) -> set[str]:
    return {name for name in os.listdir(folder) if name.endswith(".txt")}


def _frame_key(stem: str) -> str:
    """The frame a file stem names: digits by their value (``3`` and ``000003`` alike, as a
    split's ``3`` finds ``000003.txt``), anything else as written."""
    return str(int(stem)) if stem.isascii() and stem.isdigit() else stem


def _check_one_file_per_frame(folder: Path, names: Iterable[str]) -> None:
    """:class:`KittiFormatError` naming both files when two ``.txt`` files of ``folder`` name
    the same frame (``3.txt`` and ``000003.txt``): each would count as a frame of its own,
    or one would be picked silently."""
    first: dict[str, str] = {}
    for name in sorted(names, key=lambda n: (len(n), n)):
        key = _frame_key(name[: -len(".txt")])
        if key in first:
            raise KittiFormatError(
                f"{first[key]!r} and {name!r} name the same frame ({key}); keep one of them",
                path=folder,
            )
        first[key] = name


def _counted(n: int, what: str) -> str:
    return f"{n} {what}{'' if n == 1 else 's'}"


def _examples(names: Iterable[str], k: int = 3) -> str:
    ordered = sorted(names)
    return ", ".join(repr(name) for name in ordered[:k]) + (", ..." if len(ordered) > k else "")


#: the journal cod-core's prediction keeps while it moves its folders into its output folder
PUBLISH_JOURNAL = ".publish.json"
_PREDICTION_PARTS = ("data", "image_only", "label_2")


def check_no_cut_publish(folder: Path) -> None:
    """:class:`KittiFormatError` when ``folder`` (``OUT``, or its ``data/``, ``image_only/`` or
    ``label_2/``) belongs to a prediction whose publish was cut short: its ``data/`` may be new
    and its ``label_2/`` old."""
    folder = folder.resolve()
    candidates = [folder] + ([folder.parent] if folder.name in _PREDICTION_PARTS else [])
    for out in candidates:
        if (out / PUBLISH_JOURNAL).exists():
            raise KittiFormatError(
                f"a prediction stopped while its results moved in here ({PUBLISH_JOURNAL}): "
                "its data/ and label_2/ may not belong together; run the prediction again",
                path=out,
            )


def resolve_result_dir(result_dir: str | Path, frame_ids: Sequence[str] | None = None) -> Path:
    """The folder that holds the result ``.txt`` files: ``result_dir`` or its ``data/``.

    ``data/`` is taken when ``result_dir`` itself holds no ``.txt`` file, or (given the
    ``frame_ids``) none that names a frame, e.g. ``OUT/log.txt`` beside ``OUT/data/``.
    Result files in both (given ``frame_ids``: files naming a frame in both) are an
    ambiguous layout, a :class:`KittiFormatError` naming the folder: taking one of them
    would ignore the other's files without a word.
    """
    result_dir = _folder(Path(result_dir), "result folder")
    check_no_cut_publish(result_dir)
    data = result_dir / "data"
    if not data.is_dir():
        return result_dir
    own = _txt_names(result_dir)
    if not own:
        return data
    inside = _txt_names(data)
    if frame_ids is not None:  # by the frame a name gives (``3.txt`` is frame 000003's)
        wanted = {_frame_key(fid) for fid in frame_ids}
        own = {n for n in own if _frame_key(n[: -len(".txt")]) in wanted}
        inside = {n for n in inside if _frame_key(n[: -len(".txt")]) in wanted}
    if own and inside:
        raise KittiFormatError(
            f"ambiguous result folder: it holds result files ({_examples(own)}) and so does "
            f"its data/ folder ({_counted(len(inside), 'file')}); keep the results in one of them",
            path=result_dir,
        )
    return data if inside else result_dir


def _label_path(gt_dir: Path, frame_id: str) -> Path:
    path = gt_dir / f"{frame_id}.txt"
    if not path.is_file() and frame_id.isdigit():
        padded = gt_dir / f"{int(frame_id):06d}.txt"
        if padded.is_file():
            return padded
    return path


def _read_label(gt_dir: Path, frame_id: str) -> tuple[Path, str]:
    path = gt_dir / f"{frame_id}.txt"
    if not path.exists() and not path.is_symlink():
        path = _label_path(gt_dir, frame_id)
        if not path.exists() and not path.is_symlink():
            raise KittiFormatError(f"{path}: label file of frame {frame_id!r} not found")
    return path, read_text(path)


def _candidate_names(frame_ids: Sequence[str]) -> list[str]:
    """Stems a frame id may have on disk: as given and, for digits, zero-padded to 6."""
    return list(frame_ids) + [f"{int(f):06d}" for f in frame_ids if f.isdigit()]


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


def _unknown_type_note(folder: Path, frames: Sequence[KittiObjects], role: str) -> str | None:
    """One message for the lines of ``frames`` whose type is no KITTI type, with each type's
    line and file counts (the devkit matches them to no class and says nothing); DAIR-V2X-I's
    own types are expected and not reported."""
    names = [f.names for f in frames if len(f)]
    if not names:
        return None
    frame = np.repeat(np.arange(len(names)), [len(n) for n in names])
    uniq, inverse = np.unique(np.concatenate(names), return_inverse=True)
    known = {t.lower() for t in (*KITTI_TYPES, *DAIR_V2X_TYPES)}
    found = []  # (lines, name, files), most lines first
    for k, name in enumerate(uniq.tolist()):
        if name.lower() not in known:
            lines = inverse == k
            found.append((int(lines.sum()), name, len(np.unique(frame[lines]))))
    if not found:
        return None
    found.sort(key=lambda item: (-item[0], item[1]))
    items = ", ".join(
        f"{name!r} ({_counted(n, role + ' line')} in {_counted(files, 'file')})"
        for n, name, files in found[:5]
    )
    if len(found) > 5:
        items += f" and {len(found) - 5} more"
    types = ", ".join(KITTI_TYPES)
    if len(found) == 1:
        return f"{folder}: class {items} is not a KITTI type ({types}); its lines are not evaluated"
    return f"{folder}: classes {items} are not KITTI types ({types}); their lines are not evaluated"


def load_kitti_dirs(
    gt_dir: str | Path,
    result_dir: str | Path,
    *,
    split: str | Path | None = None,
    on_frame: Callable[[int, int], None] | None = None,
) -> LoadedFrames:
    """Read ground truth and results of all frames (or those of ``split``).

    ``on_frame(i, n)`` is called after each frame is read (for progress bars). Raises
    :class:`KittiFormatError` for a missing label file, a malformed line, a frame listed
    twice, two files naming one frame or result files both in ``result_dir`` and its
    ``data/``. Lines of a type that is no KITTI type get a message (``messages``). Warns
    with :class:`NoResultsWarning` if no frame has a result file (the folder holds no
    ``.txt`` file, or none that names a ground-truth frame).
    """
    gt_dir = _folder(Path(gt_dir), "ground-truth label folder")
    check_no_cut_publish(gt_dir)  # OUT/label_2 of a prediction cut short
    if split is not None:
        frame_ids = read_split(split)
        _check_one_file_per_frame(gt_dir, _txt_names(gt_dir))
    else:
        frame_ids = list_frame_ids(gt_dir)
    res_dir = resolve_result_dir(result_dir, _candidate_names(frame_ids))
    result_files = _txt_names(res_dir)
    _check_one_file_per_frame(res_dir, result_files)
    # a frame's result file by the frame it names: ``3.txt`` is frame 000003's, as a split's
    # ``3`` is (a deviation: the devkit opens only ``%06d.txt`` and scores frame 000003 as
    # without detections; the check above makes the name unambiguous)
    result_of = {_frame_key(name[: -len(".txt")]): name for name in result_files}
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
    seen: dict[str, str] = {}
    for i, frame_id in enumerate(frame_ids):
        label_path, text = _read_label(gt_dir, frame_id)
        stem = label_path.stem
        if stem in seen:
            raise KittiFormatError(
                f"{split}: frames {seen[stem]!r} and {frame_id!r} are the same label file "
                f"{label_path}; it would count twice"
            )
        seen[stem] = frame_id
        stems.append(stem)
        gt_paths.append(str(label_path))
        gt_texts.append(text)
        result_name = result_of.get(_frame_key(stem))
        if result_name is not None:
            result_path = res_dir / result_name
            dt_stems.append(stem)
            dt_paths.append(str(result_path))
            dt_texts.append(read_text(result_path))
        if on_frame is not None:
            on_frame(i + 1, n)
    gt = _objects(stems, gt_paths, gt_texts, "label")
    found = dict(zip(dt_stems, _objects(dt_stems, dt_paths, dt_texts, "result")))
    dt = [found.get(stem) or KittiObjects.empty(stem, with_score=True) for stem in stems]
    missing = [stem for stem in stems if stem not in found]
    for folder, frames, role in ((gt_dir, gt, "label"), (res_dir, found.values(), "result")):
        note = _unknown_type_note(folder, list(frames), role)
        if note is not None:
            messages.append(note)
    if missing and len(missing) < n:
        messages.append(
            f"{len(missing)} of {n} frames have no result file in {res_dir} "
            "and count as frames without detections"
        )
    elif missing and result_files:
        example = ", ".join(repr(name) for name in sorted(result_files)[:3])
        message = (
            f"{res_dir}: none of the {n} frames has a result file: its {len(result_files)} "
            f".txt file(s) ({example}{', ...' if len(result_files) > 3 else ''}) name no "
            f"ground-truth frame (frames look like {stems[0]!r}); every AP is 0"
        )
        warnings.warn(message, NoResultsWarning, stacklevel=2)
        messages.append(message)
    return LoadedFrames(frame_ids=stems, gt=gt, dt=dt, missing_results=missing, messages=messages)
