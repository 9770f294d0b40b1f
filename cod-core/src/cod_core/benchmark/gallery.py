"""A gallery of validation frames: what each method returned, drawn with ``cod data show``'s code.

One picture per frame, a 2 x 2 grid: rows ``cod`` and ``projection``, columns the true
calibration and the ``paper`` noise. Each cell is the camera image with every detection's 2D
box (the result file's bbox columns) and its 3D box projected through the calibration the
method used, in one colour and with its id (the result line), over a bird's-eye panel with the
points and the same 3D boxes in the same colours.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np

from cod_core.geometry import Calibration, CalibrationNoise, camera_to_lidar_boxes
from cod_core.structures import Annotations, Frame

#: detections drawn: score at least this (the result files keep every detection)
DRAW_SCORE = 0.3
CELL_SCALE = 0.5
#: every cell's bird's-eye panel: the same forward range (m) and shape, so cells compare
BEV_RANGE = (-5.0, 60.0)
BEV_ASPECT = 0.45


@dataclass(frozen=True, kw_only=True)
class GalleryCell:
    """One method under one calibration: its result folder and the noise it was predicted with."""

    title: str
    result_dir: Path
    noise: CalibrationNoise | None


def detections_as_annotations(
    result_file: Path, frame: Frame, *, min_score: float = DRAW_SCORE
) -> tuple[Annotations, np.ndarray]:
    """A result file's lines with score >= ``min_score`` as :class:`Annotations` (LiDAR boxes
    back through the camera frame the 3D columns were written in — the true calibration, or its
    gravity-aligned frame for a tilted camera such as DAIR's — bbox columns as 2D boxes) and
    their line numbers (ids)."""
    from cod_core.kitti_objects import box_calibration
    from cod_eval import read_kitti_file

    if not result_file.is_file():
        return Annotations.empty(), np.zeros(0, np.int64)
    objects = read_kitti_file(result_file, kind="result")
    keep = np.flatnonzero(np.asarray(objects.score) >= min_score)
    boxes3d = camera_to_lidar_boxes(
        objects.location[keep],
        objects.dimensions[keep],
        objects.rotation_y[keep],
        box_calibration(frame.calib),
    ).astype(np.float32)
    n = len(keep)
    names = [f"{objects.names[i]} {objects.score[i]:.2f}" for i in keep]
    annotations = Annotations(
        boxes3d=boxes3d.reshape(n, 7),
        boxes2d=np.asarray(objects.bbox[keep], np.float32).reshape(n, 4),
        labels=np.zeros(n, np.int64),
        names=names,
        truncation=np.zeros(n, np.float32),
        occlusion=np.zeros(n, np.int64),
        alpha=np.zeros(n, np.float32),
        dontcare_boxes2d=np.zeros((0, 4), np.float32),
    )
    return annotations, keep


def _label(panel: np.ndarray, text: str) -> np.ndarray:
    bar = np.zeros((26, panel.shape[1], 3), np.uint8)
    cv2.putText(bar, text, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (235, 235, 235), 1, cv2.LINE_AA)
    return np.concatenate([bar, panel], axis=0)


def render_cell(frame: Frame, cell: GalleryCell) -> np.ndarray:
    """Camera panel (2D boxes, 3D boxes through the method's calibration) over the BEV panel."""
    from cod_datasets.show import draw_bev, draw_camera, object_colours

    annotations, ids = detections_as_annotations(
        cell.result_dir / "data" / f"{frame.frame_id}.txt", frame
    )
    used: Calibration = (
        frame.calib if cell.noise is None else cell.noise.apply(frame.calib, frame.frame_id)
    )
    # the drawing code projects through frame.calib: give it the calibration the method used
    names = [f"id{int(i)} {name}" for i, name in zip(ids, annotations.names)]
    drawn = replace(
        frame, calib=used, calib_used=used, annotations=replace(annotations, names=names), meta={}
    )
    colours = object_colours(max(len(ids), 1))
    width = frame.image.shape[1]
    bev = draw_bev(drawn, colours, width=width, height=int(width * BEV_ASPECT), x_range=BEV_RANGE)
    picture = np.concatenate([draw_camera(drawn, colours), bev], axis=0)
    picture = cv2.resize(picture, None, fx=CELL_SCALE, fy=CELL_SCALE, interpolation=cv2.INTER_AREA)
    return _label(picture, f"{cell.title}: {len(ids)} detections (score >= {DRAW_SCORE})")


def _pad_to(panel: np.ndarray, height: int, width: int) -> np.ndarray:
    out = np.zeros((height, width, 3), np.uint8)
    out[: panel.shape[0], : panel.shape[1]] = panel
    return out


def render_gallery_frame(frame: Frame, grid: Sequence[Sequence[GalleryCell]]) -> np.ndarray:
    """The grid of cells (rows x columns) as one RGB picture."""
    cells = [[render_cell(frame, c) for c in row] for row in grid]
    height = max(c.shape[0] for row in cells for c in row)
    width = max(c.shape[1] for row in cells for c in row)
    rows = [np.concatenate([_pad_to(c, height, width) for c in row], axis=1) for row in cells]
    return _label(np.concatenate(rows, axis=0), f"frame {frame.frame_id}")


def write_gallery(
    frames: Sequence[Frame], grid: Sequence[Sequence[GalleryCell]], out_dir: Path
) -> list[Path]:
    """One PNG per frame in ``out_dir`` (atomically); returns the paths."""
    from cod_core.benchmark.run_directory import atomic_write_bytes

    written = []
    for frame in frames:
        picture = render_gallery_frame(frame, grid)
        ok, data = cv2.imencode(".png", picture[..., ::-1])
        if not ok:  # pragma: no cover - OpenCV failure
            raise RuntimeError(f"could not encode the gallery picture of frame {frame.frame_id}")
        written.append(atomic_write_bytes(out_dir / f"{frame.frame_id}.png", data.tobytes()))
    return written
