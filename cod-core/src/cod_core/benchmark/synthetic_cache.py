"""The synthetic data of ``cod run``: generated once into a cache folder, reused after.

The folder is ``$COD_CACHE/synthetic/<key>`` (default ``~/.cache/cod/synthetic/<key>``), where
the key covers the generator version and every generator option (format, frames, split, seed,
scene options), so a changed option or a new generator never reuses stale files. A set is
generated into a temporary sibling folder and renamed into place when complete: an interrupted
generation leaves nothing that a later run could mistake for a finished set.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

CACHE_ENV = "COD_CACHE"


def cache_root() -> Path:
    """``$COD_CACHE`` or ``~/.cache/cod``."""
    env = os.environ.get(CACHE_ENV)
    return Path(env).expanduser() if env else Path.home() / ".cache" / "cod"


def synthetic_key(options: Mapping[str, Any]) -> str:
    """The cache key of a synthetic set: cod_datasets' own key when it has one, else a hash of
    the generator version and every option (sorted JSON)."""
    from cod_datasets import synthetic

    own = getattr(synthetic, "synthetic_cache_key", None)
    if own is not None:
        return f"{options.get('format', 'kitti')}-{own(**options)}"
    payload = {"generator_version": synthetic.GENERATOR_VERSION, **options}
    digest = hashlib.sha256(json.dumps(payload, sort_keys=True, default=str).encode()).hexdigest()
    return f"{options.get('format', 'kitti')}-v{synthetic.GENERATOR_VERSION}-{digest[:16]}"


def ensure_synthetic(
    options: Mapping[str, Any],
    *,
    on_frame: Callable[[int, int], None] | None = None,
    root: Path | None = None,
    workers: int = 2,
) -> tuple[Path, bool]:
    """The folder of the synthetic set described by ``options``; generated when not cached.

    Args:
        options: ``write_synthetic_dataset`` keywords without ``out_dir`` and ``on_frame``
            (``format``, ``frames``, ``seed``, ``split``, scene options).
        on_frame: progress callback ``(done, total)`` while generating.
        root: cache root (default :func:`cache_root`).
        workers: processes that render frames side by side (the set is the same for any
            number; two use both cores of the laptop ``cod run`` targets).

    Returns:
        ``(folder, generated)``: ``generated`` is False when the set came from the cache.
    """
    from cod_datasets.synthetic import write_synthetic_dataset

    folder = (root or cache_root()) / "synthetic" / synthetic_key(options)
    complete = folder / "cod_cache.json"
    if complete.is_file():
        return folder, False
    folder.parent.mkdir(parents=True, exist_ok=True)
    staging = folder.parent / f".{folder.name}.{os.getpid()}.partial"
    shutil.rmtree(staging, ignore_errors=True)
    try:
        write_synthetic_dataset(
            out_dir=staging, on_frame=on_frame, workers=workers, **dict(options)
        )
        (staging / "cod_cache.json").write_text(
            json.dumps({"options": dict(options)}, indent=2, default=str) + "\n", encoding="utf-8"
        )
        if folder.exists():  # another run finished the same set meanwhile: keep theirs
            shutil.rmtree(staging, ignore_errors=True)
        else:
            os.replace(staging, folder)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return folder, True
