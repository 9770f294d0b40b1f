"""Frames and detections as KITTI objects (:class:`cod_eval.KittiObjects`): the one conversion.

- :func:`frame_to_kitti` — a frame's annotations as KITTI label objects, DontCare regions
  included, 3D fields in the rectified camera frame of the frame's own (true) calibration.
- :func:`detections_to_kitti` — :class:`~cod_core.structures.Detections3D` or
  :class:`~cod_core.structures.ConsistentDetections` as KITTI result objects. 3D columns go
  through the frame's TRUE calibration; the bbox columns are the consistent detections' own
  2D boxes, or, for bare 3D detections, the projected corners through the true calibration.
- :func:`image_only_to_kitti` — :class:`~cod_core.structures.Detections2D` as result objects
  whose 3D fields say "not given" (-1 / -1000 / -10, as in KITTI).
- :func:`as_written` — the objects exactly as a KITTI file written by cod-eval's writer reads
  back. Evaluating ``as_written`` objects in memory gives the same AP as evaluating the files.

Dataset adapters hold label values (truncation, alpha, bbox) as float32. A float32 value
converted to float64 is not the decimal that was read (0.3 becomes 0.30000001192...), which
moves a car truncated exactly 0.30 out of KITTI's "moderate". Such fields are recovered as the
shortest decimal that rounds to the float32 value (:func:`exact_float64`), which is the label
file's decimal; float64 inputs are kept as they are.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from cod_core.geometry import (
    Calibration,
    boxes3d_to_boxes2d,
    lidar_to_camera_boxes,
    observation_angle,
)
from cod_core.structures import ConsistentDetections, Detections2D, Detections3D, Frame
from cod_eval.kitti_format import KittiObjects, format_kitti_lines, parse_kitti_text

__all__ = [
    "DONTCARE",
    "MAX_CAMERA_TILT",
    "as_written",
    "box_calibration",
    "camera_tilt",
    "detections_to_kitti",
    "exact_float64",
    "frame_to_kitti",
    "image_only_to_kitti",
]

DONTCARE = "DontCare"
#: cameras tilted further from gravity get their 3D columns in the gravity-aligned frame
MAX_CAMERA_TILT = float(np.deg2rad(2.0))
#: KITTI's "not given" values of the 3D fields of a line
NO_ALPHA, NO_SIZE, NO_LOCATION, NO_ROTATION = -10.0, -1.0, -1000.0, -10.0


def _numpy(value: np.ndarray | torch.Tensor) -> np.ndarray:
    if isinstance(value, torch.Tensor):
        return value.detach().cpu().numpy()
    return np.asarray(value)


def exact_float64(value: np.ndarray | torch.Tensor) -> np.ndarray:
    """``value`` as float64; float32 (and float16) values become the shortest decimal that
    rounds to them (float32 0.3 → 0.3, not 0.30000001192). Float64 input is returned as is."""
    array = _numpy(value)
    if array.dtype in (np.float32, np.float16):
        return array.astype(str).astype(np.float64)
    return array.astype(np.float64)


def _names(labels: np.ndarray, class_names: Sequence[str]) -> np.ndarray:
    if not len(labels):
        return np.zeros((0,), dtype=str)
    if labels.min() < 0 or labels.max() >= len(class_names):
        raise ValueError(
            f"detection labels {labels.min()}..{labels.max()} do not index the class list "
            f"{tuple(class_names)}"
        )
    return np.array([class_names[int(i)] for i in labels], dtype=str)


def camera_tilt(calib: Calibration) -> float:
    """Angle (radians) between the rectified camera's y axis and gravity (LiDAR -z)."""
    down = calib.velo_to_rect[:3, :3] @ np.array([0.0, 0.0, -1.0])
    return float(np.arccos(np.clip(down[1] / np.linalg.norm(down), -1.0, 1.0)))


def box_calibration(calib: Calibration) -> Calibration:
    """The calibration the 3D columns go through: ``calib`` itself for a camera within
    :data:`MAX_CAMERA_TILT` of gravity (KITTI), else the gravity-aligned camera frame of
    DESIGN.md (origin at the camera, y down along gravity, z forward horizontal, x right;
    only the camera's yaw kept), in which cod-eval's 3D and BEV IoU hold."""
    if camera_tilt(calib) <= MAX_CAMERA_TILT:
        return calib
    down = calib.velo_to_rect[:3, :3] @ np.array([0.0, 0.0, -1.0])
    y = down / np.linalg.norm(down)
    forward = np.array([0.0, 0.0, 1.0]) - y[2] * y
    z = forward / np.linalg.norm(forward)
    aligned = np.stack([np.cross(y, z), y, z])  # rows: the new axes in rectified coordinates
    r0 = calib.R0_rect
    return calib.with_tr_velo_to_cam(np.linalg.inv(r0) @ aligned @ r0 @ calib.Tr_velo_to_cam)


def _camera_boxes(
    boxes3d: np.ndarray, frame: Frame
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(N, 7) LiDAR boxes → location (N, 3), dimensions (N, 3), rotation_y (N,), alpha (N,)
    in the camera frame of the frame's true calibration (:func:`box_calibration`)."""
    if frame.calib is None:
        raise ValueError(f"frame {frame.frame_id}: no calibration, so no KITTI camera boxes")
    location, dims, ry = lidar_to_camera_boxes(boxes3d.reshape(-1, 7), box_calibration(frame.calib))
    alpha = observation_angle(location, ry) if len(boxes3d) else np.zeros(0)
    return location, dims, ry, alpha


def frame_to_kitti(frame: Frame) -> KittiObjects:
    """The frame's annotations as KITTI label objects: every labelled object (neighbour classes
    such as Van included), then one ``DontCare`` line per DontCare region (3D fields
    "not given"), with the label file's decimals for truncation, alpha and bbox."""
    if frame.annotations is None:
        raise ValueError(f"frame {frame.frame_id}: no annotations to convert")
    ann = frame.annotations
    boxes = np.asarray(_numpy(ann.boxes3d), dtype=np.float64).reshape(-1, 7)
    location, dims, ry, _ = _camera_boxes(boxes, frame)
    dontcare = exact_float64(ann.dontcare_boxes2d).reshape(-1, 4)
    d = len(dontcare)
    names = [str(n) for n in ann.names] + [DONTCARE] * d
    return KittiObjects(
        frame_id=frame.frame_id,
        names=np.array(names, dtype=str) if names else np.zeros((0,), dtype=str),
        truncation=np.concatenate([exact_float64(ann.truncation).reshape(-1), np.full(d, -1.0)]),
        occlusion=np.concatenate(
            [_numpy(ann.occlusion).astype(np.int64).reshape(-1), np.full(d, -1, np.int64)]
        ),
        alpha=np.concatenate([exact_float64(ann.alpha).reshape(-1), np.full(d, NO_ALPHA)]),
        bbox=np.concatenate([exact_float64(ann.boxes2d).reshape(-1, 4), dontcare]),
        dimensions=np.concatenate([dims.reshape(-1, 3), np.full((d, 3), NO_SIZE)]),
        location=np.concatenate([location.reshape(-1, 3), np.full((d, 3), NO_LOCATION)]),
        rotation_y=np.concatenate([ry.reshape(-1), np.full(d, NO_ROTATION)]),
    )


def detections_to_kitti(
    detections: Detections3D | ConsistentDetections, frame: Frame, class_names: Sequence[str]
) -> KittiObjects:
    """Detections of one frame as KITTI result objects (truncation and occlusion -1).

    ``ConsistentDetections``: one line per detection, in order (a line's position is the
    object's id), bbox columns from ``boxes2d``. ``Detections3D``: the bbox is the 2D box of the
    projected corners through the frame's true calibration, and detections that project
    outside the image are dropped. 3D columns always come from the true calibration.
    """
    if isinstance(detections, ConsistentDetections):
        boxes = detections.boxes3d.detach().cpu().double().numpy().reshape(-1, 7)
        boxes2d = detections.boxes2d.detach().cpu().double().numpy().reshape(-1, 4)
        scores = detections.scores.detach().cpu().double().numpy()
        labels = detections.labels.detach().cpu().numpy()
    else:
        boxes = detections.boxes.detach().cpu().double().numpy().reshape(-1, 7)
        scores = detections.scores.detach().cpu().double().numpy()
        labels = detections.labels.detach().cpu().numpy()
        if frame.calib is None:
            raise ValueError(f"frame {frame.frame_id}: no calibration, so no image boxes")
        boxes2d, valid = boxes3d_to_boxes2d(boxes, frame.calib, frame.image_size)
        boxes, scores, labels, boxes2d = boxes[valid], scores[valid], labels[valid], boxes2d[valid]
    location, dims, ry, alpha = _camera_boxes(boxes, frame)
    return KittiObjects(
        frame_id=frame.frame_id,
        names=_names(labels, class_names),
        alpha=alpha,
        bbox=boxes2d.reshape(-1, 4),
        dimensions=dims.reshape(-1, 3),
        location=location.reshape(-1, 3),
        rotation_y=ry.reshape(-1),
        score=scores,
    )


def image_only_to_kitti(
    detections: Detections2D, frame_id: str, class_names: Sequence[str]
) -> KittiObjects:
    """Image-branch detections as KITTI result objects with the 3D fields "not given"."""
    boxes2d = detections.boxes.detach().cpu().double().numpy().reshape(-1, 4)
    n = len(boxes2d)
    return KittiObjects(
        frame_id=str(frame_id),
        names=_names(detections.labels.detach().cpu().numpy(), class_names),
        alpha=np.full(n, NO_ALPHA),
        bbox=boxes2d,
        dimensions=np.full((n, 3), NO_SIZE),
        location=np.full((n, 3), NO_LOCATION),
        rotation_y=np.full(n, NO_ROTATION),
        score=detections.scores.detach().cpu().double().numpy(),
    )


def as_written(objects: KittiObjects) -> KittiObjects:
    """``objects`` as they read back from the KITTI file cod-eval's writer makes of them
    (same decimals, same column values), so in-memory evaluation equals file evaluation."""
    kind = "result" if objects.score is not None else "label"
    names, values = parse_kitti_text(  # our own text: an inverted box scores as the devkit's
        format_kitti_lines(objects), path=f"<{objects.frame_id}>", kind=kind, allow_inverted=True
    )
    return KittiObjects.from_columns(
        objects.frame_id, np.array(names, dtype=str), values, kind=kind
    )
