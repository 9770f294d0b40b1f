"""Labels of a synthetic frame, measured on the render and the LiDAR sweep.

- 2D box: the tight box of the object's pixels as if nothing stood in front of it (amodal),
  inside the image, in continuous pixel coordinates (pixel centres at integers, so a pixel
  covers ±0.5), clipped to ``[0, W-1] × [0, H-1]`` like projected boxes.
- Truncation: the share of the projected 3D box's area outside the image.
- Occlusion: from the visible share of the amodal mask — level 0 below 10 % hidden, 1 below
  50 %, 2 below 90 %, 3 above.
- DontCare: an object too small or too far to label (2D height under ``min_height`` px, farther
  than ``max_distance`` m, or fewer than ``min_pixels`` visible pixels) becomes a DontCare region
  (its visible pixels' box). An object seen by neither sensor is not labelled at all.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cod_core.geometry import (
    BOX_EDGES,
    NEAR_PLANE,
    box_corners,
    lidar_to_camera_boxes,
    observation_angle,
)
from cod_datasets.synthetic.camera import CameraRender
from cod_datasets.synthetic.lidar import LidarScan
from cod_datasets.synthetic.rigs import SensorRig
from cod_datasets.synthetic.scene import Scene
from cod_eval.kitti_objects import KittiObjects
from cod_eval.kitti_writer import format_kitti_lines


@dataclass(kw_only=True)
class ObjectLabel:
    """One labelled object, KITTI fields plus its LiDAR-frame box and diagnostics."""

    name: str
    truncation: float
    occlusion: int
    alpha: float
    bbox: np.ndarray  # (4,) x1, y1, x2, y2
    dimensions: np.ndarray  # (3,) h, w, l
    location: np.ndarray  # (3,) bottom centre, rectified camera frame
    rotation_y: float
    box_lidar: np.ndarray  # (7,)
    lidar_points: int
    visible_fraction: float


@dataclass(kw_only=True)
class FrameLabels:
    """The objects and the DontCare regions (D, 4) of one frame."""

    objects: list[ObjectLabel]
    dontcare: np.ndarray


@dataclass(frozen=True, kw_only=True)
class LabelRules:
    """Thresholds for turning an object into a DontCare region."""

    min_height: float = 25.0
    max_distance: float = 75.0
    min_pixels: int = 40


def _occlusion_level(hidden: float) -> int:
    if hidden < 0.1:
        return 0
    if hidden < 0.5:
        return 1
    if hidden < 0.9:
        return 2
    return 3


def projected_extent(box: np.ndarray, rig: SensorRig) -> np.ndarray | None:
    """Unclipped ``(u0, v0, u1, v1)`` of a LiDAR box's projection (near-plane cut), or None."""
    T = rig.calib.velo_to_rect
    rect = box_corners(box[None])[0] @ T[:3, :3].T + T[:3, 3]
    start, end = rect[BOX_EDGES[:, 0]], rect[BOX_EDGES[:, 1]]
    z0, z1 = start[:, 2], end[:, 2]
    crosses = (z0 - NEAR_PLANE) * (z1 - NEAR_PLANE) < 0
    t = np.where(crosses, (NEAR_PLANE - z0) / np.where(crosses, z1 - z0, 1.0), 0.0)
    cut = start + t[:, None] * (end - start)
    pts = np.concatenate([rect[rect[:, 2] >= NEAR_PLANE], cut[crosses]])
    if len(pts) == 0:
        return None
    P = rig.calib.P2
    hom = pts @ P[:, :3].T + P[:, 3]
    uv = hom[:, :2] / hom[:, 2:3]
    return np.array([uv[:, 0].min(), uv[:, 1].min(), uv[:, 0].max(), uv[:, 1].max()])


def _mask_box(mask: np.ndarray, window, image_size) -> np.ndarray:
    rows = np.flatnonzero(mask.any(axis=1))
    cols = np.flatnonzero(mask.any(axis=0))
    h, w = image_size
    x1 = window[1].start + cols[0] - 0.5
    x2 = window[1].start + cols[-1] + 0.5
    y1 = window[0].start + rows[0] - 0.5
    y2 = window[0].start + rows[-1] + 0.5
    return np.array(
        [np.clip(x1, 0, w - 1), np.clip(y1, 0, h - 1), np.clip(x2, 0, w - 1), np.clip(y2, 0, h - 1)]
    )


def make_labels(
    scene: Scene,
    rig: SensorRig,
    render: CameraRender,
    scan: LidarScan,
    rules: LabelRules = LabelRules(),
) -> FrameLabels:
    """Labels of every object of ``scene`` from its render and sweep."""
    h, w = rig.image_size
    counts = np.bincount(scan.object_index[scan.object_index >= 0], minlength=len(scene.objects))
    objects: list[ObjectLabel] = []
    dontcare: list[np.ndarray] = []
    for j, obj in enumerate(scene.objects):
        mask = render.masks[j]
        n_points = int(counts[j]) if j < len(counts) else 0
        if mask is None:
            continue
        amodal_px = int(mask.amodal.sum())
        visible_px = int(mask.visible.sum())
        if visible_px == 0 and n_points < 5:
            continue
        bbox = _mask_box(mask.amodal, mask.window, (h, w))
        distance = float(
            np.hypot(obj.box[0] - rig.lidar_origin[0], obj.box[1] - rig.lidar_origin[1])
        )
        too_small = (bbox[3] - bbox[1]) < rules.min_height or visible_px < rules.min_pixels
        if too_small or distance > rules.max_distance:
            if visible_px > 0:
                dontcare.append(_mask_box(mask.visible, mask.window, (h, w)))
            continue
        extent = projected_extent(obj.box, rig)
        truncation = 0.0
        if extent is not None:
            full = max((extent[2] - extent[0]) * (extent[3] - extent[1]), 1e-6)
            cu0, cv0 = np.clip(extent[0], 0, w - 1), np.clip(extent[1], 0, h - 1)
            cu1, cv1 = np.clip(extent[2], 0, w - 1), np.clip(extent[3], 0, h - 1)
            truncation = float(np.clip(1.0 - (cu1 - cu0) * (cv1 - cv0) / full, 0.0, 1.0))
        location, dims, ry = lidar_to_camera_boxes(obj.box[None].astype(np.float64), rig.calib)
        alpha = float(observation_angle(location, ry)[0])
        objects.append(
            ObjectLabel(
                name=obj.name,
                truncation=truncation,
                occlusion=_occlusion_level(1.0 - visible_px / max(amodal_px, 1)),
                alpha=alpha,
                bbox=bbox,
                dimensions=dims[0],
                location=location[0],
                rotation_y=float(ry[0]),
                box_lidar=obj.box.copy(),
                lidar_points=n_points,
                visible_fraction=visible_px / max(amodal_px, 1),
            )
        )
    return FrameLabels(objects=objects, dontcare=np.array(dontcare, np.float64).reshape(-1, 4))


def kitti_label_text(labels: FrameLabels) -> str:
    """The KITTI ``label_2`` file: 15 columns per object, then the DontCare lines.

    Written by cod-eval's KITTI writer (:func:`cod_eval.kitti_writer.format_kitti_lines`, two
    decimals), so the file reads back through the same parser as every other label file.
    """
    objects, dontcare = labels.objects, np.asarray(labels.dontcare, np.float64).reshape(-1, 4)
    n, d = len(objects), len(dontcare)

    def column(values: list, width: int, fill: float) -> np.ndarray:
        rows = np.asarray(values, np.float64).reshape(n, width)
        return np.concatenate([rows, np.full((d, width), fill)])

    kitti = KittiObjects(
        frame_id="",
        names=[o.name for o in objects] + ["DontCare"] * d,
        truncation=column([o.truncation for o in objects], 1, -1.0)[:, 0],
        occlusion=np.concatenate([[o.occlusion for o in objects], np.full(d, -1)]).astype(int),
        alpha=column([o.alpha for o in objects], 1, -10.0)[:, 0],
        bbox=np.concatenate(
            [np.asarray([o.bbox for o in objects], np.float64).reshape(n, 4), dontcare]
        ),
        dimensions=column([o.dimensions for o in objects], 3, -1.0),
        location=column([o.location for o in objects], 3, -1000.0),
        rotation_y=column([o.rotation_y for o in objects], 1, -10.0)[:, 0],
    )
    return format_kitti_lines(kitti)
