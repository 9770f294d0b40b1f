"""Write synthetic datasets to disk in the real KITTI and DAIR-V2X-I layouts.

KITTI: ``out_dir/{training,testing}/{velodyne,image_2,calib,label_2}`` and
``out_dir/ImageSets/{split}.txt``. DAIR-V2X-I: ``out_dir/{image,velodyne,calib/...,label/...}``,
``data_info.json`` and ``split_data.json``. Both get ``synthetic_meta.json`` (generator version,
seed, options and, for DAIR, the calibration error written on purpose).

Every file is written atomically, and the same ``seed`` gives byte-identical files.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable, Mapping
from functools import partial
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from cod_core.errors import CodInputError
from cod_datasets.fileio import atomic_write_bytes, atomic_write_text
from cod_datasets.synthetic.camera import render_camera
from cod_datasets.synthetic.frame_pool import map_frames
from cod_datasets.synthetic.labels import LabelRules, kitti_label_text, make_labels
from cod_datasets.synthetic.lidar import simulate_lidar
from cod_datasets.synthetic.rigs import SensorRig, kitti_rig
from cod_datasets.synthetic.scene import SceneOptions, build_scene
from cod_datasets.synthetic.settings import (
    FORMATS,
    GENERATOR_VERSION,
    resolve_split,
    synthetic_cache_key,
)

#: Written into a folder before a set's first file and removed after its ``synthetic_meta.json``
#: (written last): a folder holding it is an unfinished set, which the next use may replace;
#: a folder holding dataset files without it or a meta file is not one (a real KITTI root).
UNFINISHED_MARKER = ".synthetic-unfinished.tmp"

#: What a dataset folder may hold besides a synthetic set's own files is nothing: ``overwrite``
#: deletes only these entries, and refuses to touch a folder holding anything else.
DATASET_ENTRIES = frozenset(
    {
        "training",
        "testing",
        "ImageSets",
        "image",
        "velodyne",
        "calib",
        "label",
        "data_info.json",
        "split_data.json",
        "synthetic_meta.json",
    }
)


def png_params(level: int) -> list[int]:
    """OpenCV PNG options for zlib ``level`` 0–9.

    0 (the default of the generator) stores the image without compression: 1.4 MB per KITTI
    frame, written in about 1 ms. 1–9 compress with Huffman coding only and the "sub" filter
    (the sensor noise leaves little for slower settings to find): about 0.8 MB, 12 ms at level 1.
    """
    if not 0 <= int(level) <= 9:
        raise ValueError(f"png_level must be 0..9, got {level}")
    if int(level) == 0:
        return [cv2.IMWRITE_PNG_COMPRESSION, 0, cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_NONE]
    return [
        cv2.IMWRITE_PNG_COMPRESSION,
        int(level),
        cv2.IMWRITE_PNG_STRATEGY,
        cv2.IMWRITE_PNG_STRATEGY_HUFFMAN_ONLY,
        cv2.IMWRITE_PNG_FILTER,
        cv2.IMWRITE_PNG_FILTER_SUB,
    ]


def frame_rng(seed: int, index: int) -> np.random.Generator:
    """The generator of frame ``index`` under ``seed`` (frames are independent of each other)."""
    return np.random.default_rng(np.random.SeedSequence([int(seed), int(index), 0xC0D]))


def render_frame(
    rig: SensorRig, options: SceneOptions, rng: np.random.Generator, rules: LabelRules
):
    """Scene, sweep, render and labels of one frame."""
    scene = build_scene(rng, rig, options)
    scan = simulate_lidar(scene, rig, rng)
    render = render_camera(scene, rig, rng)
    labels = make_labels(scene, rig, render, scan, rules)
    return scene, scan, render, labels


def write_kitti_frame(
    root: Path,
    frame_id: str,
    *,
    rig: SensorRig,
    options: SceneOptions,
    rng: np.random.Generator,
    labelled: bool,
    png_level: int = 0,
) -> None:
    """Write one KITTI-format frame under ``root`` (``training`` or ``testing`` folder)."""
    _, scan, render, labels = render_frame(rig, options, rng, LabelRules())
    atomic_write_bytes(root / "velodyne" / f"{frame_id}.bin", scan.points.astype("<f4", copy=False))
    ok, png = cv2.imencode(".png", render.image[..., ::-1], png_params(png_level))
    if not ok:  # pragma: no cover - OpenCV failure
        raise RuntimeError(f"could not encode the image of frame {frame_id}")
    atomic_write_bytes(root / "image_2" / f"{frame_id}.png", png)
    atomic_write_text(root / "calib" / f"{frame_id}.txt", rig.calib.to_kitti_text())
    if labelled:
        atomic_write_text(root / "label_2" / f"{frame_id}.txt", kitti_label_text(labels))


def _write_kitti_index(
    index: int, *, out: Path, tests: set[int], options: SceneOptions, seed: int, png_level: int
) -> None:
    """Frame ``index`` of a KITTI-format set (a picklable job of :func:`map_frames`)."""
    test = index in tests
    write_kitti_frame(
        out / ("testing" if test else "training"),
        f"{index:06d}",
        rig=kitti_rig(),
        options=options,
        rng=frame_rng(seed, index),
        labelled=not test,
        png_level=png_level,
    )


def write_synthetic_dataset(
    *,
    out_dir: str | Path,
    format: str = "kitti",
    frames: int,
    seed: int,
    split: Mapping[str, int] | None = None,
    png_level: int = 0,
    overwrite: bool = False,
    on_frame: Callable[[int, int], None] | None = None,
    workers: int = 1,
    **scene_options: object,
) -> Path:
    """Generate ``frames`` frames and write them in ``format``; returns the dataset root.

    Args:
        out_dir: dataset root (created). It must be empty or absent unless ``overwrite``.
        format: ``"kitti"`` or ``"dair-v2x-i"``.
        frames: number of frames (ids ``000000`` …).
        seed: the same seed gives byte-identical files.
        split: frames per split in id order, e.g. ``{"train": 8, "val": 2}``; a ``"test"`` split
            of a KITTI dataset goes to ``testing/`` without labels. Default: 80 % train, rest val.
        png_level: zlib level of the KITTI PNG images (:func:`png_params`; 0: not compressed).
        overwrite: ``out_dir`` may hold a dataset (a set's folders and files only): it is
            deleted first, so no frame of the old set is left behind. A folder holding anything
            else is refused either way.
        on_frame: called as ``on_frame(done, total)`` after each frame is written (progress bars).
        workers: processes that render frames side by side (the files are the same for any
            number: each frame has its own seeded generator).
        scene_options: :class:`SceneOptions` fields and :class:`PlacementCounts` fields
            (``cars=(2, 6)``, ``pedestrians=(0, 3)``, ``cross_prob=0.5``, ...); DAIR also takes
            ``calibration_error_deg``, ``calibration_error_m`` and ``image_scale`` (0 < s ≤ 1:
            images of round(1080 s) × round(1920 s) pixels, intrinsics scaled to match).

    Raises:
        ValueError: a bad option (before anything is written).
        CodInputError: ``out_dir`` is a file, or holds files and ``overwrite`` is False, or
            holds files that are not part of a dataset.
    """
    key = synthetic_cache_key(  # validates every option
        format=format, frames=frames, seed=seed, split=split, png_level=png_level, **scene_options
    )
    out = Path(out_dir)
    prepare_output_folder(out, overwrite=overwrite)
    out.mkdir(parents=True, exist_ok=True)
    (out / UNFINISHED_MARKER).write_text("a synthetic set is being written here\n")
    # an exception leaves the marker: the folder is an unfinished set, replaced on next use
    written = _write_set(out, format=format, frames=frames, seed=seed, split=split, key=key,
                         png_level=png_level, on_frame=on_frame, workers=workers,
                         scene_options=scene_options)  # fmt: skip
    (out / UNFINISHED_MARKER).unlink()
    return written


def _write_set(
    out: Path,
    *,
    format: str,
    frames: int,
    seed: int,
    split: Any,
    key: str,
    png_level: int,
    on_frame: Any,
    workers: int,
    scene_options: dict[str, Any],
) -> Path:
    splits = resolve_split(frames, split)
    if format == "dair-v2x-i":
        from cod_datasets.synthetic.dair_writer import write_dair_dataset

        return write_dair_dataset(
            out=out,
            frames=frames,
            seed=seed,
            splits=splits,
            cache_key=key,
            on_frame=on_frame,
            workers=workers,
            **scene_options,
        )
    options = SceneOptions.from_kwargs(**scene_options)
    tests = set(splits.get("test", []))
    job = partial(
        _write_kitti_index, out=out, tests=tests, options=options, seed=seed, png_level=png_level
    )
    order = [index for indices in splits.values() for index in indices]
    map_frames(job, order, workers=workers, on_frame=on_frame)
    for name, indices in splits.items():
        atomic_write_text(out / "ImageSets" / f"{name}.txt", "".join(f"{i:06d}\n" for i in indices))
    write_meta(
        out,
        {
            "format": format,
            "frames": frames,
            "seed": seed,
            "split": {k: len(v) for k, v in splits.items()},
            "png_level": int(png_level),
            "scene_options": _jsonable(scene_options),
            "cache_key": key,
        },
    )
    return out


def prepare_output_folder(out: Path, *, overwrite: bool) -> None:
    """Make sure ``out`` is an empty folder to write a set into (see ``overwrite`` of
    :func:`write_synthetic_dataset`)."""
    if out.is_symlink() and not out.exists():
        raise CodInputError("output folder is a dangling symbolic link", path=out)
    if out.exists() and not out.is_dir():
        raise CodInputError("output path exists and is not a folder", path=out)
    entries = sorted(out.iterdir()) if out.is_dir() else []
    if not entries:
        return
    if not overwrite:
        what = "a synthetic set" if (out / "synthetic_meta.json").exists() else "files"
        raise CodInputError(
            f"output folder already holds {what} ({', '.join(e.name for e in entries[:4])}"
            f"{', ...' if len(entries) > 4 else ''}); choose an empty folder, or replace it "
            "with --force (overwrite=True in Python)",
            path=out,
        )
    foreign = [
        e.name
        for e in entries
        if e.name not in DATASET_ENTRIES
        and not (e.name.startswith(".") and e.name.endswith(".tmp"))
    ]
    if foreign:
        raise CodInputError(
            f"output folder holds files that are not part of a dataset ({', '.join(foreign[:4])}"
            f"{', ...' if len(foreign) > 4 else ''}); not deleting them: choose another folder",
            path=out,
        )
    for entry in entries:
        if entry.is_dir() and not entry.is_symlink():
            shutil.rmtree(entry)
        else:
            entry.unlink()


__all__ = [
    "DATASET_ENTRIES",
    "FORMATS",
    "GENERATOR_VERSION",
    "UNFINISHED_MARKER",
    "frame_rng",
    "png_params",
    "prepare_output_folder",
    "render_frame",
    "write_kitti_frame",
    "write_meta",
    "write_synthetic_dataset",
]


def write_meta(out: Path, fields: dict[str, object]) -> None:
    """``synthetic_meta.json``: generator version and everything needed to regenerate the set."""
    meta = {"generator": "cod_datasets.synthetic", "version": GENERATOR_VERSION, **fields}
    atomic_write_text(
        out / "synthetic_meta.json", json.dumps(meta, indent=2, sort_keys=True) + "\n"
    )


def _jsonable(options: Mapping[str, object]) -> dict[str, object]:
    return {k: list(v) if isinstance(v, tuple) else v for k, v in sorted(options.items())}
