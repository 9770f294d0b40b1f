"""Write synthetic datasets to disk in the real KITTI and DAIR-V2X-I layouts.

KITTI: ``out_dir/{training,testing}/{velodyne,image_2,calib,label_2}`` and
``out_dir/ImageSets/{split}.txt``. DAIR-V2X-I: ``out_dir/{image,velodyne,calib/...,label/...}``,
``data_info.json`` and ``split_data.json``. Both get ``synthetic_meta.json`` (generator version,
seed, options and, for DAIR, the calibration error written on purpose).

Every file is written atomically, and the same ``seed`` gives byte-identical files.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from pathlib import Path

import cv2
import numpy as np

from cod_datasets.fileio import atomic_write_bytes, atomic_write_text
from cod_datasets.synthetic.camera import render_camera
from cod_datasets.synthetic.labels import LabelRules, kitti_label_text, make_labels
from cod_datasets.synthetic.lidar import simulate_lidar
from cod_datasets.synthetic.rigs import SensorRig, kitti_rig
from cod_datasets.synthetic.scene import SceneOptions, build_scene

#: Bumped whenever the same seed would give other files.
GENERATOR_VERSION = "2"
FORMATS = ("kitti", "dair-v2x-i")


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


def resolve_split(frames: int, split: Mapping[str, int] | None) -> dict[str, list[int]]:
    """Frame indices per split. ``None``: 80 % train, the rest val (at least one each when possible).

    Raises:
        ValueError: counts that are negative or do not add up to ``frames``.
    """
    if frames < 1:
        raise ValueError(f"frames must be at least 1, got {frames}")
    if split is None:
        n_val = max(1, round(frames * 0.2)) if frames >= 2 else 0
        split = {"train": frames - n_val, "val": n_val}
    counts = {str(k): int(v) for k, v in split.items()}
    if any(v < 0 for v in counts.values()) or sum(counts.values()) != frames:
        raise ValueError(f"split {counts} must be non-negative counts adding up to frames={frames}")
    out, start = {}, 0
    for name, n in counts.items():
        out[name] = list(range(start, start + n))
        start += n
    return out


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


def write_synthetic_dataset(
    *,
    out_dir: str | Path,
    format: str = "kitti",
    frames: int,
    seed: int,
    split: Mapping[str, int] | None = None,
    png_level: int = 0,
    on_frame: Callable[[int, int], None] | None = None,
    **scene_options: object,
) -> Path:
    """Generate ``frames`` frames and write them in ``format``; returns the dataset root.

    Args:
        out_dir: dataset root (created).
        format: ``"kitti"`` or ``"dair-v2x-i"``.
        frames: number of frames (ids ``000000`` …).
        seed: the same seed gives byte-identical files.
        split: frames per split in id order, e.g. ``{"train": 8, "val": 2}``; a ``"test"`` split
            of a KITTI dataset goes to ``testing/`` without labels. Default: 80 % train, rest val.
        png_level: zlib level of the KITTI PNG images (:func:`png_params`; 0: not compressed).
        on_frame: called as ``on_frame(done, total)`` after each frame is written (progress bars).
        scene_options: :class:`SceneOptions` fields and :class:`PlacementCounts` fields
            (``cars=(2, 6)``, ``pedestrians=(0, 3)``, ``cross_prob=0.5``, ...); DAIR also takes
            ``calibration_error_deg`` and ``calibration_error_m``.
    """
    if format not in FORMATS:
        raise ValueError(f"unknown synthetic format {format!r}; choose one of {', '.join(FORMATS)}")
    png_params(png_level)  # raises on a bad level before anything is written
    out = Path(out_dir)
    splits = resolve_split(frames, split)
    if format == "dair-v2x-i":
        if png_level:
            raise ValueError("png_level applies to the KITTI format (DAIR images are JPEG)")
        from cod_datasets.synthetic.dair_writer import write_dair_dataset

        return write_dair_dataset(
            out=out, frames=frames, seed=seed, splits=splits, on_frame=on_frame, **scene_options
        )
    options = SceneOptions.from_kwargs(**scene_options)
    rig = kitti_rig()
    done = 0
    for name, indices in splits.items():
        folder = out / ("testing" if name == "test" else "training")
        for index in indices:
            write_kitti_frame(
                folder,
                f"{index:06d}",
                rig=rig,
                options=options,
                rng=frame_rng(seed, index),
                labelled=name != "test",
                png_level=png_level,
            )
            done += 1
            if on_frame is not None:
                on_frame(done, frames)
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
        },
    )
    return out


def write_meta(out: Path, fields: dict[str, object]) -> None:
    """``synthetic_meta.json``: generator version and everything needed to regenerate the set."""
    meta = {"generator": "cod_datasets.synthetic", "version": GENERATOR_VERSION, **fields}
    atomic_write_text(
        out / "synthetic_meta.json", json.dumps(meta, indent=2, sort_keys=True) + "\n"
    )


def _jsonable(options: Mapping[str, object]) -> dict[str, object]:
    return {k: list(v) if isinstance(v, tuple) else v for k, v in sorted(options.items())}
