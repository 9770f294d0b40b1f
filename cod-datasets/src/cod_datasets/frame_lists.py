"""The frame list of a root without split lists, and the hint for a root one level too deep.

:func:`frames_from_folders` lists the frame ids found in the folders a reader reads (KITTI:
``velodyne/*.bin``, ``calib/*.txt``, ``label_2/*.txt``, ``image_2/*.png``); a frame that has a
file in one of them but not in another is an error naming the missing file, never a frame left
out. :func:`parent_hint` says when a root given to a reader looks like a folder inside a dataset
root (``ROOT/training``, a ``velodyne`` folder), so an error can name the folder meant.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from cod_core.errors import CodInputError


def _stems(folder: Path, suffix: str) -> set[str]:
    """The ids of ``folder/*{suffix}``; hidden files (macOS ``._000001.bin``) are no frames."""
    return {p.stem for p in folder.glob(f"*{suffix}") if not p.name.startswith(".")}


def frames_from_folders(parts: Mapping[str, tuple[Path, str]], *, base: Path) -> list[str]:
    """The sorted ids of every frame found in the folders of ``parts``.

    Args:
        parts: per file kind (``"point cloud"``, ``"label"``, as the reader's errors name them)
            the folder and the file suffix the reader reads it from. A folder that does not
            exist is left out here (the reader's one-line error names its file on access).
        base: the folder the folders are named from in the message.

    Raises:
        CodInputError: a frame found in one folder lacks its file in another. The message names
            the first such file (in id order), the kinds the frame has, and how many of the
            frames found lack a file.
    """
    found = {what: _stems(folder, suffix) for what, (folder, suffix) in parts.items()}
    found = {what: ids for what, ids in found.items() if parts[what][0].is_dir()}
    every = set().union(*found.values())
    incomplete = sorted(i for i in every if any(i not in ids for ids in found.values()))
    if incomplete:
        frame_id = incomplete[0]
        lacking = next(what for what, ids in found.items() if frame_id not in ids)
        folder, suffix = parts[lacking]
        has = [what for what, ids in found.items() if frame_id in ids]
        has_text = ", ".join(has[:-1]) + (" and " if len(has) > 1 else "") + has[-1]
        folders = ", ".join(f"{parts[what][0].relative_to(base)}/" for what in found)
        raise CodInputError(
            f"{lacking} file not found, but frame {frame_id!r} has a {has_text} file "
            f"({len(incomplete)} of {len(every)} frames found in {folders} lack a file)",
            path=folder / f"{frame_id}{suffix}",
        )
    return sorted(every)


def _holds(folder: Path, pattern: str) -> bool:
    return folder.is_dir() and next(iter(folder.glob(pattern)), None) is not None


def parent_hint(root: Path) -> str:
    """Why ``root`` looks like a folder inside a dataset root, and which folder to pass; ``""``
    when it does not.

    Recognized: a KITTI ``training/`` or ``testing/`` folder (``label_2/``, ``image_2/`` or
    ``velodyne/*.bin`` right inside), a point cloud folder (``*.bin`` or ``*.pcd`` right
    inside) and a DAIR-V2X-I ``label/`` or ``calib/`` folder.
    """
    parent = root.parent if root.name not in ("", "..") else root.absolute().parent
    if any((root / d).is_dir() for d in ("label_2", "image_2")) or _holds(
        root / "velodyne", "*.bin"
    ):
        return (
            "looks like the training/ or testing/ folder of a KITTI root, not a dataset root: "
            f"pass its parent {parent}"
        )
    if _holds(root, "*.bin") or _holds(root, "*.pcd"):
        return (
            "holds point cloud files itself, so it is a velodyne/ folder, not a dataset root: "
            "pass the dataset root above it"
        )
    if any((root / d).is_dir() for d in ("virtuallidar", "camera_intrinsic")):
        return (
            "looks like the label/ or calib/ folder of a DAIR-V2X-I root, not a dataset root: "
            f"pass its parent {parent}"
        )
    return ""
