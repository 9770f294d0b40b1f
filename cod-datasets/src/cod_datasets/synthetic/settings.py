"""The options of the synthetic generator: defaults, validation, canonical form and cache key.

Every option that changes the written files is part of :func:`generator_settings` — format,
frame count, seed, the split (its order too: the first split gets the first ids), PNG level,
DAIR image scale and calibration error, every scene option with its default filled in (layout,
counts, crossing probability, viewpoint) — and of the generator version. Two calls give the same
files exactly when their settings are equal, which is what :func:`synthetic_cache_key` hashes.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Mapping
from typing import Any

from cod_datasets.synthetic.placement import PlacementCounts
from cod_datasets.synthetic.scene import SceneOptions

#: Bumped whenever the same seed would give other files. 3: the DAIR pole camera's near field is
#: kept clear and DAIR takes ``image_scale`` (the KITTI files are those of version 2).
GENERATOR_VERSION = "3"
FORMATS = ("kitti", "dair-v2x-i")

#: Image scale of the DAIR-V2X-I sets ``cod run`` and the ``synthetic`` dataset make: 960×540
#: images, about 2.5-3x the generation rate of full resolution (see the package README).
#: ``write_synthetic_dataset`` itself defaults to full resolution (DAIR's 1920×1080).
DEFAULT_DAIR_IMAGE_SCALE = 0.5

#: Object counts of the DAIR-V2X-I scenes (a wider, longer view than KITTI's).
DAIR_COUNTS: dict[str, Any] = dict(
    cars=(8, 24),
    parked_fraction=0.25,
    van_fraction=0.1,
    large_fraction=0.08,
    pedestrians=(2, 10),
    cyclists=(1, 5),
    s_window=(8.0, 110.0),
)


def split_name_problem(name: str) -> str | None:
    """Why ``name`` cannot name a split list (``ImageSets/{name}.txt``), or None when it can.

    A name is a plain word (letters, digits, ``_``, ``-``): ``../x`` would write outside the
    dataset, an empty name a hidden ``ImageSets/.txt``. ``all`` is taken: the readers' ``all``
    is every frame, so an ``all`` list would never be read."""
    if not name:
        return "a split name is empty"
    if not (name.isascii() and all(c.isalnum() or c in "_-" for c in name)):
        return f"split name {name!r} is not a plain word (letters, digits, '_', '-')"
    if name == "all":
        return "split name 'all' is taken (the readers' 'all' is every frame)"
    return None


def resolve_split(frames: int, split: Mapping[str, int] | None) -> dict[str, list[int]]:
    """Frame indices per split. ``None``: 80 % train, the rest val (at least one each when possible).

    Raises:
        ValueError: a split name that is not a plain word (:func:`split_name_problem`), counts
            that are negative or do not add up to ``frames``.
    """
    if frames < 1:
        raise ValueError(f"frames must be at least 1, got {frames}")
    if split is None:
        n_val = max(1, round(frames * 0.2)) if frames >= 2 else 0
        split = {"train": frames - n_val, "val": n_val}
    counts = {str(k): int(v) for k, v in split.items()}
    for name in counts:
        problem = split_name_problem(name)
        if problem:
            raise ValueError(problem)
    folded = [name.lower() for name in counts]
    if len(set(folded)) < len(folded):  # ImageSets/TRAIN.txt is train.txt where case is folded
        raise ValueError(f"split names {sorted(counts)} differ only in case")
    if any(v < 0 for v in counts.values()) or sum(counts.values()) != frames:
        raise ValueError(f"split {counts} must be non-negative counts adding up to frames={frames}")
    out, start = {}, 0
    for name, n in counts.items():
        out[name] = list(range(start, start + n))
        start += n
    return out


def dair_scene_options(**scene_options: Any) -> SceneOptions:
    """The :class:`SceneOptions` of a DAIR-V2X-I set: a pole viewpoint, crossings more often
    (0.6) and :data:`DAIR_COUNTS`, each overridable by ``scene_options``."""
    count_fields = PlacementCounts.__dataclass_fields__
    counts = {k: v for k, v in scene_options.items() if k in count_fields}
    rest = {k: v for k, v in scene_options.items() if k not in count_fields}
    return SceneOptions.from_kwargs(
        **{"viewpoint": "pole", "cross_prob": 0.6, **rest, **DAIR_COUNTS, **counts}
    )


def _plain(value: Any) -> Any:
    """JSON-able form: tuples as lists, dataclasses as dicts, numpy scalars as Python numbers."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if hasattr(value, "item") and callable(value.item):
        return value.item()
    return value


def generator_settings(
    *,
    format: str = "kitti",
    frames: int,
    seed: int,
    split: Mapping[str, int] | None = None,
    png_level: int = 0,
    image_scale: float = 1.0,
    calibration_error_deg: float = 0.5,
    calibration_error_m: float = 0.05,
    **scene_options: Any,
) -> dict[str, Any]:
    """Everything that decides the written files, defaults filled in (JSON-able).

    Takes the keyword arguments of :func:`~cod_datasets.synthetic.write_synthetic_dataset`
    (those that change files). Raises ``ValueError`` for an unknown format or scene option, a
    split that does not add up, a PNG level or image scale out of range, or an option that does
    not apply to the format.
    """
    if format not in FORMATS:
        raise ValueError(f"unknown synthetic format {format!r}; choose one of {', '.join(FORMATS)}")
    if not 0 <= int(png_level) <= 9:
        raise ValueError(f"png_level must be 0..9, got {png_level}")
    if not 0.0 < float(image_scale) <= 1.0:
        raise ValueError(f"image_scale must be in (0, 1], got {image_scale}")
    splits = resolve_split(int(frames), split)
    settings: dict[str, Any] = {
        "version": GENERATOR_VERSION,
        "format": format,
        "frames": int(frames),
        "seed": int(seed),
        "split": [[name, len(ids)] for name, ids in splits.items()],
    }
    if format == "kitti":
        if float(image_scale) != 1.0:
            raise ValueError("image_scale applies to the DAIR-V2X-I format (KITTI keeps 1242x375)")
        if (calibration_error_deg, calibration_error_m) != (0.5, 0.05):
            raise ValueError("calibration_error_deg/_m apply to the DAIR-V2X-I format")
        settings["png_level"] = int(png_level)
        settings["scene"] = _plain(SceneOptions.from_kwargs(**scene_options))
        return settings
    if png_level:
        raise ValueError("png_level applies to the KITTI format (DAIR images are JPEG)")
    settings["image_scale"] = float(image_scale)
    settings["calibration_error"] = [float(calibration_error_deg), float(calibration_error_m)]
    settings["scene"] = _plain(dair_scene_options(**scene_options))
    return settings


def synthetic_cache_key(**options: Any) -> str:
    """A 16-hex-digit key of a synthetic set: equal for two option sets exactly when they write
    the same files (:func:`generator_settings`; the generator version included).

    ``options`` are the keyword arguments of ``write_synthetic_dataset`` other than ``out_dir``,
    ``on_frame`` and ``overwrite`` (which do not change the files; they are ignored here).
    """
    for ignored in ("out_dir", "on_frame", "overwrite"):
        options.pop(ignored, None)
    text = json.dumps(generator_settings(**options), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]


__all__ = [
    "DAIR_COUNTS",
    "DEFAULT_DAIR_IMAGE_SCALE",
    "FORMATS",
    "GENERATOR_VERSION",
    "dair_scene_options",
    "generator_settings",
    "resolve_split",
    "split_name_problem",
    "synthetic_cache_key",
]
