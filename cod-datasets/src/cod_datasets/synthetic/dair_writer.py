"""Synthetic DAIR-V2X-I datasets: a pole-mounted rig over a street, written in the DAIR layout.

By default the *written* ``virtuallidar_to_camera`` extrinsic differs from the one the frame was
rendered with by a fixed small error (a rotation of ``calibration_error_deg`` about an axis and a
translation of ``calibration_error_m`` along a direction, both drawn once from the seed), as the
real dataset's calibration is known to be imprecise (DAIR-V2X #57). The exact extrinsic goes to
``calib/virtuallidar_to_camera_true/`` and the error to ``synthetic_meta.json``.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from functools import partial
from pathlib import Path

import cv2
import numpy as np

from cod_datasets.fileio import atomic_write_bytes, atomic_write_text
from cod_datasets.pcd import write_pcd
from cod_datasets.synthetic.frame_pool import map_frames
from cod_datasets.synthetic.labels import FrameLabels, LabelRules
from cod_datasets.synthetic.rigs import dair_rig
from cod_datasets.synthetic.settings import dair_scene_options
from cod_datasets.synthetic.writer import _jsonable, frame_rng, render_frame, write_meta

#: Labelling thresholds at full resolution (1920×1080); scaled with the image.
DAIR_LABEL_RULES = LabelRules(min_height=12.0, max_distance=150.0, min_pixels=60)


def scaled_label_rules(image_scale: float) -> LabelRules:
    """:data:`DAIR_LABEL_RULES` for images scaled by ``image_scale``: heights in pixels times s,
    pixel counts times s²."""
    base = DAIR_LABEL_RULES
    return LabelRules(
        min_height=base.min_height * image_scale,
        max_distance=base.max_distance,
        min_pixels=max(1, round(base.min_pixels * image_scale**2)),
    )


def calibration_error(
    seed: int, rotation_deg: float, translation_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """The fixed extrinsic error of a dataset: ``(R_err (3, 3), t_err (3,))`` in the camera frame."""
    rng = np.random.default_rng([int(seed), 0xCA11B])
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    angle = np.deg2rad(rotation_deg)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    R = np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K
    return R, direction * translation_m


def _extrinsic_json(tr: np.ndarray) -> str:
    data = {"rotation": tr[:, :3].tolist(), "translation": tr[:, 3:4].tolist()}
    return json.dumps(data, indent=1) + "\n"


def _label_json(labels: FrameLabels) -> str:
    objects = []
    for o in labels.objects:
        x, y, z, l, w, h, yaw = (float(v) for v in o.box_lidar)
        objects.append(
            {
                "type": o.name,
                "truncated_state": "0" if o.truncation < 0.1 else "1",
                "occluded_state": str(min(o.occlusion, 2)),
                "alpha": f"{o.alpha:.6f}",
                "2d_box": dict(
                    zip(("xmin", "ymin", "xmax", "ymax"), (round(float(v), 6) for v in o.bbox))
                ),
                "3d_dimensions": {"h": round(h, 6), "w": round(w, 6), "l": round(l, 6)},
                "3d_location": {"x": round(x, 6), "y": round(y, 6), "z": round(z, 6)},
                "rotation": round(yaw, 6),
            }
        )
    return json.dumps(objects, indent=1) + "\n"


def _write_dair_index(
    index: int,
    *,
    out: Path,
    seed: int,
    options: object,
    rules: LabelRules,
    image_scale: float,
    intrinsic: str,
    written_tr: np.ndarray,
    true_tr: np.ndarray,
) -> dict[str, str]:
    """Frame ``index`` of a DAIR-V2X-I set (a picklable job of :func:`map_frames`); returns its
    ``data_info.json`` entry."""
    rig = dair_rig(image_scale=image_scale)
    fid = f"{index:06d}"
    _, scan, render, labels = render_frame(rig, options, frame_rng(seed, index), rules)
    write_pcd(out / "velodyne" / f"{fid}.pcd", scan.points)
    ok, jpg = cv2.imencode(".jpg", render.image[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, 95])
    if not ok:  # pragma: no cover - OpenCV failure
        raise RuntimeError(f"could not encode the image of frame {fid}")
    atomic_write_bytes(out / "image" / f"{fid}.jpg", jpg.tobytes())
    atomic_write_text(out / "calib" / "camera_intrinsic" / f"{fid}.json", intrinsic)
    atomic_write_text(
        out / "calib" / "virtuallidar_to_camera" / f"{fid}.json", _extrinsic_json(written_tr)
    )
    atomic_write_text(
        out / "calib" / "virtuallidar_to_camera_true" / f"{fid}.json", _extrinsic_json(true_tr)
    )
    text = _label_json(labels)
    atomic_write_text(out / "label" / "virtuallidar" / f"{fid}.json", text)
    atomic_write_text(out / "label" / "camera" / f"{fid}.json", text)
    return {
        "frame_id": fid,
        "image_path": f"image/{fid}.jpg",
        "pointcloud_path": f"velodyne/{fid}.pcd",
        "calib_camera_intrinsic_path": f"calib/camera_intrinsic/{fid}.json",
        "calib_virtuallidar_to_camera_path": f"calib/virtuallidar_to_camera/{fid}.json",
        "label_camera_std_path": f"label/camera/{fid}.json",
        "label_lidar_std_path": f"label/virtuallidar/{fid}.json",
    }


def write_dair_dataset(
    *,
    out: Path,
    frames: int,
    seed: int,
    splits: dict[str, list[int]],
    calibration_error_deg: float = 0.5,
    calibration_error_m: float = 0.05,
    image_scale: float = 1.0,
    cache_key: str | None = None,
    on_frame: Callable[[int, int], None] | None = None,
    workers: int = 1,
    **scene_options: object,
) -> Path:
    """Write a synthetic DAIR-V2X-I dataset (see the module docstring); returns ``out``.

    ``image_scale`` (0 < s ≤ 1) renders round(1080 s) × round(1920 s) images through intrinsics
    scaled by s (:func:`~cod_datasets.synthetic.rigs.dair_rig`); the labelling thresholds in
    pixels scale with it (heights by s, pixel counts by s²), so about the same objects are
    labelled. ``cache_key`` goes to ``synthetic_meta.json``; ``workers`` processes render frames
    side by side (same files for any number).
    """
    options = dair_scene_options(**scene_options)
    rig = dair_rig(image_scale=float(image_scale))
    R_err, t_err = calibration_error(seed, calibration_error_deg, calibration_error_m)
    true_tr = rig.calib.Tr_velo_to_cam
    written_tr = np.concatenate(
        [R_err @ true_tr[:, :3], (R_err @ true_tr[:, 3] + t_err)[:, None]], axis=1
    )
    K = rig.calib.P2[:, :3]
    intrinsic = (
        json.dumps(
            {
                "cam_D": [0.0] * 5,
                "cam_K": K.reshape(-1).tolist(),
                "height": rig.image_size[0],
                "width": rig.image_size[1],
            }
        )
        + "\n"
    )
    rules = scaled_label_rules(image_scale)
    job = partial(
        _write_dair_index,
        out=out,
        seed=seed,
        options=options,
        rules=rules,
        image_scale=float(image_scale),
        intrinsic=intrinsic,
        written_tr=written_tr,
        true_tr=true_tr,
    )
    info = map_frames(job, range(frames), workers=workers, on_frame=on_frame)
    atomic_write_text(out / "data_info.json", json.dumps(info, indent=1) + "\n")
    split_ids = {name: [f"{i:06d}" for i in idx] for name, idx in splits.items()}
    atomic_write_text(out / "split_data.json", json.dumps(split_ids, indent=1) + "\n")
    write_meta(
        out,
        {
            "format": "dair-v2x-i",
            "frames": frames,
            "seed": seed,
            "split": {k: len(v) for k, v in splits.items()},
            "scene_options": _jsonable(scene_options),
            "image_scale": float(image_scale),
            "image_size": list(rig.image_size),
            "cache_key": cache_key,
            "calibration_error": {
                "rotation_deg": calibration_error_deg,
                "translation_m": calibration_error_m,
                "rotation_matrix": R_err.tolist(),
                "translation": t_err.tolist(),
                "applied_to": "calib/virtuallidar_to_camera (written = error ∘ true); "
                "calib/virtuallidar_to_camera_true holds the extrinsic used to render",
            },
        },
    )
    return out


__all__ = ["DAIR_LABEL_RULES", "calibration_error", "scaled_label_rules", "write_dair_dataset"]
