"""Small in-memory frames for unit and conformance tests (not the synthetic benchmark data).

Each frame has a flat ground (z = -1.73 m in the LiDAR frame, as KITTI's sensor height), a few
objects whose points are sampled on their boxes' surfaces, a KITTI-like calibration, optional
flat-shaded images, and annotations consistent with all of it. The benchmark's realistic data
comes from ``cod_datasets.synthetic``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from cod_core.geometry import (
    Calibration,
    boxes3d_to_boxes2d,
    lidar_to_camera_boxes,
    observation_angle,
)
from cod_core.structures import Annotations, Frame

SENSOR_HEIGHT = 1.73
#: Mean (dx, dy, dz) per class (KITTI statistics).
CLASS_SIZES = {
    "Car": (3.9, 1.6, 1.56),
    "Pedestrian": (0.8, 0.6, 1.73),
    "Cyclist": (1.76, 0.6, 1.73),
}


def kitti_like_calibration(image_size: tuple[int, int] = (375, 1242)) -> Calibration:
    """A calibration with KITTI's intrinsics and its usual camera-above-LiDAR mounting."""
    P2 = np.array(
        [
            [721.5377, 0.0, 609.5593, 44.85728],
            [0.0, 721.5377, 172.854, 0.2163791],
            [0.0, 0.0, 1.0, 0.002745884],
        ]
    )
    Tr = np.array([[0.0, -1.0, 0.0, 0.0], [0.0, 0.0, -1.0, -0.08], [1.0, 0.0, 0.0, -0.27]])
    return Calibration(P2=P2, R0_rect=np.eye(3), Tr_velo_to_cam=Tr, image_size=image_size)


def _surface_points(box: np.ndarray, rng: np.random.Generator, count: int) -> np.ndarray:
    """``count`` points on the faces of ``box`` (x, y, z, dx, dy, dz, yaw), (count, 3)."""
    local = rng.uniform(-0.5, 0.5, size=(count, 3))
    face = rng.integers(0, 3, size=count)
    local[np.arange(count), face] = np.sign(local[np.arange(count), face]) * 0.5
    local *= box[3:6]
    c, s = np.cos(box[6]), np.sin(box[6])
    x = local[:, 0] * c - local[:, 1] * s + box[0]
    y = local[:, 0] * s + local[:, 1] * c + box[1]
    return np.stack([x, y, local[:, 2] + box[2]], axis=1)


def toy_frames(
    n: int,
    *,
    seed: int = 0,
    class_names: Sequence[str] = ("Car", "Pedestrian", "Cyclist"),
    objects_per_frame: tuple[int, int] = (2, 5),
    with_images: bool = False,
    x_range: tuple[float, float] = (6.0, 30.0),
    y_range: tuple[float, float] = (-10.0, 10.0),
    ground_points: int = 3000,
) -> list[Frame]:
    """``n`` toy frames (deterministic in ``seed``); object classes drawn from ``class_names``.

    ``ground_points`` scattered uniformly over the ground plane (x 0-40 m, y +-20 m) are the
    clutter around the objects (150 surface points each). Scattered points are the most costly
    input of a sparse convolution (each is a pillar of its own, and a strided convolution grows
    each into nine), so a test that trains many steps can ask for fewer.
    """
    rng = np.random.default_rng(seed)
    calib = kitti_like_calibration()
    frames = []
    for index in range(n):
        boxes, names = [], []
        for _ in range(int(rng.integers(objects_per_frame[0], objects_per_frame[1] + 1))):
            name = str(class_names[int(rng.integers(len(class_names)))])
            size = np.array(CLASS_SIZES.get(name, (1.0, 1.0, 1.0))) * rng.uniform(0.9, 1.1, 3)
            for _attempt in range(20):
                centre = np.array([rng.uniform(*x_range), rng.uniform(*y_range)])
                if all(np.hypot(*(centre - b[:2])) > (size[0] + b[3]) / 2 + 0.5 for b in boxes):
                    break
            yaw = rng.uniform(-np.pi, np.pi)
            boxes.append(np.array([centre[0], centre[1], -SENSOR_HEIGHT + size[2] / 2, *size, yaw]))
            names.append(name)
        box_array = np.array(boxes, dtype=np.float64).reshape(-1, 7)
        ground = np.stack(
            [
                rng.uniform(0, 40, ground_points),
                rng.uniform(-20, 20, ground_points),
                np.full(ground_points, -SENSOR_HEIGHT),
            ],
            axis=1,
        )
        parts = [ground] + [_surface_points(b, rng, 150) for b in box_array]
        xyz = np.concatenate(parts).astype(np.float32)
        points = np.concatenate([xyz, rng.uniform(0, 1, (len(xyz), 1)).astype(np.float32)], axis=1)
        boxes2d, _valid = boxes3d_to_boxes2d(box_array, calib)
        location, _dims, ry = lidar_to_camera_boxes(box_array, calib)
        image = None
        if with_images:
            h, w = calib.image_size
            image = np.full((h, w, 3), 90, np.uint8)
            for (x1, y1, x2, y2), name in zip(boxes2d.astype(int), names):
                image[y1:y2, x1:x2] = (200, 40, 40) if name == "Car" else (40, 200, 40)
        annotations = Annotations(
            boxes3d=box_array.astype(np.float32),
            boxes2d=boxes2d.astype(np.float32),
            labels=np.array([list(class_names).index(nm) for nm in names], dtype=np.int64),
            names=names,
            truncation=np.zeros(len(names), np.float32),
            occlusion=np.zeros(len(names), np.int64),
            alpha=observation_angle(location, ry).astype(np.float32),
            dontcare_boxes2d=np.zeros((0, 4), np.float32),
            class_names=tuple(class_names),
        )
        frames.append(
            Frame(
                frame_id=f"{index:06d}",
                points=points,
                image=image,
                calib=calib,
                annotations=annotations,
            )
        )
    return frames
