"""The ``synthetic`` dataset: generates a folder on first use, then reads it with the real adapter."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from cod_core.errors import CodInputError
from cod_datasets.synthetic.settings import DEFAULT_DAIR_IMAGE_SCALE


def build_synthetic(
    root: str | os.PathLike[str],
    split: str = "train",
    *,
    frames: int = 32,
    seed: int = 0,
    format: str = "kitti",
    generate_split: dict[str, int] | None = None,
    image_scale: float | None = None,
    scene_options: dict[str, Any] | None = None,
    **adapter_options: Any,
):
    """Write ``frames`` synthetic frames to ``root`` unless it already holds that set, then read
    ``split`` with the ``kitti`` (or ``dair-v2x-i``) adapter and ``adapter_options``.

    "That set" means the same :func:`~cod_datasets.synthetic.synthetic_cache_key`: every
    generator option (format, frames, seed, split, layout and the other scene options, image
    scale) and the generator version. ``image_scale`` defaults to
    :data:`DEFAULT_DAIR_IMAGE_SCALE` for DAIR-V2X-I and 1 for KITTI. A folder without
    ``synthetic_meta.json`` (written last) is written into when it is empty or an unfinished
    set (it holds the writer's :data:`~cod_datasets.synthetic.writer.UNFINISHED_MARKER`); one
    that holds anything else is refused, as it may be a user's dataset (a KITTI root given
    with the default ``synthetic`` dataset was replaced by synthetic frames before).

    Raises:
        CodInputError: ``root`` holds a synthetic set made with other settings, or by another
            version of the generator (the same seed now gives other files), or files that are
            no synthetic set.
    """
    from cod_datasets.synthetic.settings import GENERATOR_VERSION, synthetic_cache_key
    from cod_datasets.synthetic.writer import write_synthetic_dataset

    root = Path(root)
    options: dict[str, Any] = dict(scene_options or {})
    if format == "dair-v2x-i":
        options.setdefault(
            "image_scale", DEFAULT_DAIR_IMAGE_SCALE if image_scale is None else image_scale
        )
    elif image_scale is not None:
        options["image_scale"] = image_scale
    generator = dict(format=format, frames=frames, seed=seed, split=generate_split, **options)
    try:
        key = synthetic_cache_key(**generator)
    except ValueError as exc:
        raise CodInputError(f"synthetic dataset options: {exc}", path=root) from None
    meta_path = root / "synthetic_meta.json"
    if os.path.lexists(meta_path):
        from cod_datasets.fileio import read_file_text

        try:
            meta = json.loads(read_file_text(meta_path, "synthetic meta"))
        except json.JSONDecodeError as exc:
            raise CodInputError(f"not valid JSON ({exc})", path=meta_path) from None
        wanted = {
            "format": format,
            "frames": frames,
            "seed": seed,
            "version": GENERATOR_VERSION,
            "cache_key": key,
        }
        found = {k: meta.get(k) if isinstance(meta, dict) else None for k in wanted}
        if found != wanted:
            raise CodInputError(
                f"holds a synthetic set with {found}, not {wanted} (the cache key covers every "
                "generator option: layout, split, scene options, image scale); use another folder",
                path=root,
            )
    else:
        from cod_datasets.synthetic.writer import UNFINISHED_MARKER

        entries = sorted(e.name for e in root.iterdir()) if root.is_dir() else []
        if entries and UNFINISHED_MARKER not in entries:
            raise CodInputError(
                f"holds files ({', '.join(entries[:4])}{', ...' if len(entries) > 4 else ''})"
                " but no synthetic set (no synthetic_meta.json); the synthetic dataset writes"
                " its frames into its root, so it does not write here: for your own data pass"
                " --dataset kitti (or dair-v2x-i), else use an empty folder",
                path=root,
            )
        write_synthetic_dataset(out_dir=root, overwrite=True, **generator)
    if format == "kitti":
        from cod_datasets.kitti import KittiDataset

        return KittiDataset(root, split, **adapter_options)
    from cod_datasets.dair import DairV2XIDataset

    return DairV2XIDataset(root, split, **adapter_options)
