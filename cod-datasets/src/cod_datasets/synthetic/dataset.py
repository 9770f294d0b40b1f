"""The ``synthetic`` dataset: generates a folder on first use, then reads it with the real adapter."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from cod_core.errors import CodInputError


def build_synthetic(
    root: str | os.PathLike[str],
    split: str = "train",
    *,
    frames: int = 32,
    seed: int = 0,
    format: str = "kitti",
    generate_split: dict[str, int] | None = None,
    scene_options: dict[str, Any] | None = None,
    **adapter_options: Any,
):
    """Write ``frames`` synthetic frames to ``root`` unless it already holds that set, then read
    ``split`` with the ``kitti`` (or ``dair-v2x-i``) adapter and ``adapter_options``.

    Raises:
        CodInputError: ``root`` holds a synthetic set made with other settings, or by another
            version of the generator (the same seed now gives other files).
    """
    from cod_datasets.synthetic.writer import GENERATOR_VERSION, write_synthetic_dataset

    root = Path(root)
    meta_path = root / "synthetic_meta.json"
    wanted = {"format": format, "frames": frames, "seed": seed, "version": GENERATOR_VERSION}
    if meta_path.is_file():
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
        found = {k: meta.get(k) for k in wanted}
        if found != wanted:
            raise CodInputError(
                f"holds a synthetic set with {found}, not {wanted}; use another folder", path=root
            )
    else:
        write_synthetic_dataset(
            out_dir=root,
            format=format,
            frames=frames,
            seed=seed,
            split=generate_split,
            **(scene_options or {}),
        )
    if format == "kitti":
        from cod_datasets.kitti import KittiDataset

        return KittiDataset(root, split, **adapter_options)
    from cod_datasets.dair import DairV2XIDataset

    return DairV2XIDataset(root, split, **adapter_options)
