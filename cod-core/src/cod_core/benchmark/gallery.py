"""A gallery of validation frames: what each method returned, drawn with ``cod data show``'s code.

One picture per frame, a 2 x 2 grid: rows ``cod`` and ``projection``, columns the true
calibration and the ``paper`` noise. Each cell is the camera image with every detection's 2D
box (the result file's bbox columns) and its 3D box projected through the calibration the
method used, in one colour and with its id (the result line), over a bird's-eye panel with the
points and the same 3D boxes in the same colours. The bird's-eye panel's range fits every
object of the frame (ground truth and every cell's drawn detections, with a margin), the same in
every cell so cells compare; a detection beyond the farthest range drawn is counted in the
cell's title ("N outside the panel"), never dropped silently.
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
#: every cell's bird's-eye panel: the same forward range (m) and shape, so cells compare; at
#: least this range and height / width, widened to fit the frame's objects (:func:`bev_extent`)
BEV_RANGE = (-5.0, 60.0)
BEV_ASPECT = 0.45
#: the panel at most square; objects fit with this margin (m), up to these reaches (m)
BEV_MAX_ASPECT = 1.0
BEV_MARGIN = 4.0
BEV_FAR = 160.0
BEV_SIDE = 80.0


@dataclass(frozen=True, kw_only=True)
class BevExtent:
    """A bird's-eye panel's forward range (m) and height / width; ``half_width``: the sideways
    reach (m) either side that shape gives."""

    x_range: tuple[float, float]
    aspect: float

    @property
    def half_width(self) -> float:
        return self.aspect * (self.x_range[1] - self.x_range[0]) / 2

    def outside(self, boxes3d: np.ndarray) -> int:
        """How many of the LiDAR boxes' centres lie outside the panel."""
        b = np.asarray(boxes3d, np.float64).reshape(-1, 7)
        x, y = b[:, 0], b[:, 1]
        inside = (x >= self.x_range[0]) & (x <= self.x_range[1]) & (np.abs(y) <= self.half_width)
        return int((~inside).sum())


def bev_extent(boxes: Sequence[np.ndarray]) -> BevExtent:
    """The least panel holding every box of ``boxes`` (LiDAR ``(N, 7)`` arrays) with
    :data:`BEV_MARGIN`: at least :data:`BEV_RANGE` and :data:`BEV_ASPECT`, at most square
    (a panel needing more height is widened forward instead), reaching at most
    :data:`BEV_FAR` forward and :data:`BEV_SIDE` sideways."""
    b = np.concatenate(
        [np.asarray(x, np.float64).reshape(-1, 7) for x in boxes] or [np.zeros((0, 7))]
    )
    x0, x1 = BEV_RANGE
    half = BEV_ASPECT * (x1 - x0) / 2
    if len(b):
        reach = np.hypot(b[:, 3], b[:, 4]) / 2 + BEV_MARGIN  # the box's corners, then the margin
        x0 = max(min(x0, float((b[:, 0] - reach).min())), -BEV_FAR)
        x1 = min(max(x1, float((b[:, 0] + reach).max())), BEV_FAR)
        half = min(max(half, float((np.abs(b[:, 1]) + reach).max())), BEV_SIDE)
    span = x1 - x0
    if 2 * half > BEV_MAX_ASPECT * span:  # too tall: widen the forward range instead
        x1 = x0 + 2 * half / BEV_MAX_ASPECT
        span = x1 - x0
    return BevExtent(
        x_range=(x0, x1), aspect=float(np.clip(2 * half / span, BEV_ASPECT, BEV_MAX_ASPECT))
    )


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


def _cell_detections(frame: Frame, cell: GalleryCell) -> tuple[Annotations, np.ndarray]:
    return detections_as_annotations(cell.result_dir / "data" / f"{frame.frame_id}.txt", frame)


def render_cell(frame: Frame, cell: GalleryCell, *, extent: BevExtent | None = None) -> np.ndarray:
    """Camera panel (2D boxes, 3D boxes through the method's calibration) over the BEV panel;
    ``extent``: the BEV panel's (default: fitted to the frame's ground truth and this cell)."""
    from cod_datasets.show import draw_bev, draw_camera, object_colours

    annotations, ids = _cell_detections(frame, cell)
    if extent is None:
        extent = bev_extent([_truth_boxes(frame), annotations.boxes3d])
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
    height = int(width * extent.aspect)
    bev = draw_bev(drawn, colours, width=width, height=height, x_range=extent.x_range)
    picture = np.concatenate([draw_camera(drawn, colours), bev], axis=0)
    picture = cv2.resize(picture, None, fx=CELL_SCALE, fy=CELL_SCALE, interpolation=cv2.INTER_AREA)
    outside = BevExtent(x_range=extent.x_range, aspect=height / width).outside(annotations.boxes3d)
    note = f", {outside} outside the panel" if outside else ""
    drawn_count = f"{len(ids)} detection{'' if len(ids) == 1 else 's'}"
    return _label(picture, f"{cell.title}: {drawn_count} (score >= {DRAW_SCORE}){note}")


def _truth_boxes(frame: Frame) -> np.ndarray:
    ann = frame.annotations
    return np.zeros((0, 7)) if ann is None else np.asarray(ann.boxes3d, np.float64).reshape(-1, 7)


def _pad_to(panel: np.ndarray, height: int, width: int) -> np.ndarray:
    out = np.zeros((height, width, 3), np.uint8)
    out[: panel.shape[0], : panel.shape[1]] = panel
    return out


def render_gallery_frame(frame: Frame, grid: Sequence[Sequence[GalleryCell]]) -> np.ndarray:
    """The grid of cells (rows x columns) as one RGB picture; every cell's BEV panel has the
    same range, fitted to the frame's ground truth and every cell's detections."""
    extent = bev_extent(
        [_truth_boxes(frame)] + [_cell_detections(frame, c)[0].boxes3d for row in grid for c in row]
    )
    cells = [[render_cell(frame, c, extent=extent) for c in row] for row in grid]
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
