"""Split lists of a dataset root: ``ROOT/ImageSets/{train,val}.txt``, one frame id a line.

Both readers take them (KITTI: ``ImageSets``; DAIR-V2X-I: ``split_data.json`` or
``ImageSets``). Without any list every frame belongs to every split, which is right for looking
at a folder (``cod data show``) and wrong for scoring: the validation frames would be the
training frames. :func:`write_split_lists` draws a seeded, disjoint train/val split of every
frame of a root (``cod data split``).
"""

from __future__ import annotations

import os
import random
from collections.abc import Sequence
from pathlib import Path

from cod_core.errors import CodInputError
from cod_datasets.fileio import atomic_write_text

SPLIT_NAMES: tuple[str, str] = ("train", "val")


def draw_split(ids: Sequence[str], *, val_fraction: float, seed: int) -> dict[str, list[str]]:
    """A seeded split of ``ids`` into ``train`` and ``val`` (each sorted, disjoint, together all
    of ``ids``); ``val`` gets ``round(len(ids) * val_fraction)`` frames, at least one, and
    ``train`` keeps at least one."""
    if not 0.0 < val_fraction < 1.0:
        raise ValueError(f"val_fraction must lie in (0, 1), got {val_fraction}")
    unique = sorted(set(ids))
    if len(unique) < 2:
        raise ValueError(f"a train/val split needs at least 2 frames, got {len(unique)}")
    n_val = min(len(unique) - 1, max(1, round(len(unique) * val_fraction)))
    shuffled = list(unique)
    random.Random(seed).shuffle(shuffled)
    val = set(shuffled[:n_val])
    return {
        "train": [i for i in unique if i not in val],
        "val": [i for i in unique if i in val],
    }


def write_split_lists(
    root: str | os.PathLike[str],
    ids: Sequence[str],
    *,
    val_fraction: float = 0.5,
    seed: int = 0,
    overwrite: bool = False,
) -> dict[str, Path]:
    """Write ``ROOT/ImageSets/train.txt`` and ``val.txt`` from a seeded split of ``ids``.

    Each file is written atomically. An existing list is never replaced unless ``overwrite``
    (the error names it), so a published split (KITTI's 3712/3769) is not lost by accident.

    Returns:
        the written path per split name.
    """
    folder = Path(root) / "ImageSets"
    if not overwrite:
        for name in SPLIT_NAMES:
            path = folder / f"{name}.txt"
            if os.path.lexists(path):
                raise CodInputError(
                    "a split list is already there (--force replaces it)", path=path
                )
    try:
        split = draw_split(ids, val_fraction=val_fraction, seed=seed)
    except ValueError as err:
        raise CodInputError(str(err), path=root) from None
    written = {}
    for name in SPLIT_NAMES:
        path = folder / f"{name}.txt"
        atomic_write_text(path, "".join(f"{i}\n" for i in split[name]))
        written[name] = path
    return written
