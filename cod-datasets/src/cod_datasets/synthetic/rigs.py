"""Sensor rigs: where the LiDAR and the camera sit, their rays, and the calibration to write.

The rig frame is the LiDAR frame of the written dataset: KITTI velodyne (x forward, y left, z up,
origin at the sensor, ground at z = -1.73 m), or the DAIR-V2X-I virtual-LiDAR frame (z up,
x along the view, ground at ``ground_z``).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property, lru_cache

import numpy as np

from cod_core.geometry import Calibration
from cod_datasets.synthetic.raycast import RayGrid, ray_grid

# The calibration of KITTI's 2011_09_26 drives (the most common one in the object benchmark).
_KITTI_P2 = [
    [7.215377e02, 0.0, 6.095593e02, 4.485728e01],
    [0.0, 7.215377e02, 1.728540e02, 2.163791e-01],
    [0.0, 0.0, 1.0, 2.745884e-03],
]
_KITTI_R0 = [
    [9.999239e-01, 9.837760e-03, -7.445048e-03],
    [-9.869795e-03, 9.999421e-01, -4.278459e-03],
    [7.402527e-03, 4.351614e-03, 9.999631e-01],
]
_KITTI_TR = [
    [7.533745e-03, -9.999714e-01, -6.166020e-04, -4.069766e-03],
    [1.480249e-02, 7.280733e-04, -9.998902e-01, -7.631618e-02],
    [9.998621e-01, 7.523790e-03, 1.480755e-02, -2.717806e-01],
]

#: Mounting height of KITTI's Velodyne HDL-64E above the road (metres).
KITTI_LIDAR_HEIGHT = 1.73


def hdl64_elevations() -> np.ndarray:
    """(64,) beam elevations in radians, top to bottom, like a Velodyne HDL-64E.

    The upper block of 32 lasers spans +2.0° to -8.33° (about 1/3° apart), the lower block
    -8.83° to -24.8° (about 1/2° apart).
    """
    upper = np.linspace(2.0, -8.33, 32)
    lower = np.linspace(-8.83, -24.8, 32)
    return np.deg2rad(np.concatenate([upper, lower]))


@dataclass(frozen=True, kw_only=True, eq=False)
class SensorRig:
    """A LiDAR and a camera in the rig frame.

    Attributes:
        calib: the true calibration (renders use it).
        image_size: ``(height, width)``.
        lidar_origin: (3,) LiDAR centre in the rig frame.
        elevations: (B,) beam elevations (radians, descending).
        azimuths: (A,) column azimuths (radians, ascending, in (-π, π]).
        ground_z: height of the ground plane in the rig frame.
        max_range: LiDAR returns beyond this are lost (metres).
    """

    calib: Calibration
    image_size: tuple[int, int]
    lidar_origin: np.ndarray
    elevations: np.ndarray
    azimuths: np.ndarray
    ground_z: float
    max_range: float

    @cached_property
    def lidar_dirs(self) -> np.ndarray:
        """(B, A, 3) float32 unit ray directions of the LiDAR, rig frame."""
        ce, se = np.cos(self.elevations), np.sin(self.elevations)
        ca, sa = np.cos(self.azimuths), np.sin(self.azimuths)
        dirs = np.stack(
            [
                ce[:, None] * ca[None, :],
                ce[:, None] * sa[None, :],
                np.repeat(se[:, None], len(ca), 1),
            ],
            axis=-1,
        )
        return dirs.astype(np.float32)

    @cached_property
    def camera_origin(self) -> np.ndarray:
        """(3,) optical centre of the ``P2`` camera in the rig frame."""
        M = self.calib.P2[:, :3]
        centre_rect = -np.linalg.solve(M, self.calib.P2[:, 3])
        T = self.calib.rect_to_velo
        return T[:3, :3] @ centre_rect + T[:3, 3]

    @cached_property
    def pixel_dirs(self) -> np.ndarray:
        """(H, W, 3) float32 ray directions through pixel centres (integer coordinates).

        Scaled so that the ray parameter equals depth along the rectified camera's z axis.
        """
        h, w = self.image_size
        u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        pix = np.stack([u, v, np.ones_like(u)], axis=-1)
        d_rect = pix @ np.linalg.inv(self.calib.P2[:, :3]).T
        d_rect /= d_rect[..., 2:3]
        rot = self.calib.rect_to_velo[:3, :3]
        return (d_rect @ rot.T).astype(np.float32)

    @cached_property
    def pixel_dir_norm(self) -> np.ndarray:
        """(H, W) float32 length of each pixel ray direction (metres per unit of depth)."""
        return np.linalg.norm(self.pixel_dirs, axis=-1).astype(np.float32)

    @cached_property
    def vignette(self) -> np.ndarray:
        """(H, W) float32 lens fall-off, 1 at the image centre."""
        h, w = self.image_size
        yy, xx = np.ogrid[:h, :w]
        r2 = ((xx - w / 2) / (w / 2)) ** 2 + ((yy - h / 2) / (w / 2)) ** 2
        return (1.0 - 0.18 * r2).astype(np.float32)

    @cached_property
    def lens_gain(self) -> np.ndarray:
        """(H*W,) float32 factor from scene radiance (0..1) to grey levels: 255 × vignette."""
        return (self.vignette * 255.0).reshape(-1)

    @cached_property
    def camera_rays(self) -> RayGrid:
        """The camera's pixel rays (:attr:`pixel_dirs` from :attr:`camera_origin`)."""
        return ray_grid(self.camera_origin, self.pixel_dirs, self.ground_z)

    @cached_property
    def lidar_rays(self) -> RayGrid:
        """The LiDAR's beam × azimuth rays (:attr:`lidar_dirs` from :attr:`lidar_origin`)."""
        return ray_grid(self.lidar_origin, self.lidar_dirs, self.ground_z)

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rig-frame points (..., 3) → ``(uv (..., 2), depth (...))`` through the true calibration."""
        T = self.calib.velo_to_rect
        rect = points @ T[:3, :3].T + T[:3, 3]
        P = self.calib.P2
        hom = rect @ P[:, :3].T + P[:, 3]
        depth = hom[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = hom[..., :2] / depth[..., None]
        return uv, rect[..., 2]


@lru_cache(maxsize=4)
def kitti_rig(*, azimuth_steps: int = 2048) -> SensorRig:
    """The KITTI rig: HDL-64E at 1.73 m, the 2011_09_26 camera calibration, 1242×375 images.

    One object per argument (rigs are immutable), so its cached rays serve every dataset.
    """
    calib = Calibration(
        P2=np.array(_KITTI_P2),
        R0_rect=np.array(_KITTI_R0),
        Tr_velo_to_cam=np.array(_KITTI_TR),
        image_size=(375, 1242),
        source="synthetic KITTI rig",
    )
    azimuths = -np.pi + (np.arange(azimuth_steps) + 0.5) * (2 * np.pi / azimuth_steps)
    return SensorRig(
        calib=calib,
        image_size=(375, 1242),
        lidar_origin=np.zeros(3),
        elevations=hdl64_elevations(),
        azimuths=azimuths,
        ground_z=-KITTI_LIDAR_HEIGHT,
        max_range=100.0,
    )


@lru_cache(maxsize=4)
def dair_rig(
    *,
    pole_height: float = 6.0,
    pitch_deg: float = 13.0,
    ground_z: float = -1.7,
    focal: float = 2100.0,
    beams: int = 96,
    azimuth_steps: int = 640,
    image_scale: float = 1.0,
) -> SensorRig:
    """A pole-mounted DAIR-V2X-I-like rig: camera and a forward-looking LiDAR ``pole_height`` above
    the road, the camera pitched down by ``pitch_deg``, 1920×1080 images.

    ``image_scale`` (0 < s ≤ 1) renders smaller images of the same view: ``round(1080 s) ×
    round(1920 s)`` pixels with the intrinsics scaled to match (``fx, fy, cx, cy`` times s), so
    a point projects to s times its full-resolution pixel coordinates. ``0.5`` (960×540) renders
    about four times faster; the LiDAR does not change.

    Virtual-LiDAR frame: z up, x the camera's viewing direction on the ground, ground at
    ``ground_z`` (the real DAIR frame's ground lies near -1.7 m); the sensors at
    ``(0, 0, ground_z + pole_height)``.
    """
    if not 0.0 < image_scale <= 1.0:
        raise ValueError(f"image_scale must be in (0, 1], got {image_scale}")
    h, w = round(1080 * image_scale), round(1920 * image_scale)
    f, cx, cy = focal * image_scale, 960.0 * image_scale, 540.0 * image_scale
    K = np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])
    pitch = np.deg2rad(pitch_deg)
    # Camera axes (x right, y down, z forward) in the virtual-LiDAR frame, pitched down.
    forward = np.array([np.cos(pitch), 0.0, -np.sin(pitch)])
    right = np.array([0.0, -1.0, 0.0])
    down = np.cross(forward, right)
    R_cam_from_lidar = np.stack([right, down, forward])  # rows: camera axes
    centre = np.array([0.0, 0.0, ground_z + pole_height])
    t = -R_cam_from_lidar @ centre
    calib = Calibration(
        P2=np.concatenate([K, np.zeros((3, 1))], axis=1),
        R0_rect=np.eye(3),
        Tr_velo_to_cam=np.concatenate([R_cam_from_lidar, t[:, None]], axis=1),
        image_size=(h, w),
        source="synthetic DAIR-V2X-I rig",
    )
    elevations = np.deg2rad(np.linspace(-1.0, -27.0, beams))
    half_fov = np.deg2rad(50.0)
    azimuths = -half_fov + (np.arange(azimuth_steps) + 0.5) * (2 * half_fov / azimuth_steps)
    return SensorRig(
        calib=calib,
        image_size=(h, w),
        lidar_origin=centre,
        elevations=elevations,
        azimuths=azimuths,
        ground_z=ground_z,
        max_range=200.0,
    )
