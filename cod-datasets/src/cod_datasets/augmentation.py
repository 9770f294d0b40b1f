"""Training augmentation that keeps the image and the point cloud consistent.

Every geometric step changes the point cloud, the 3D boxes *and* the calibration together, so a
3D box still projects onto the same image pixels afterwards (within float rounding):

- Global rotation by θ about the LiDAR z axis and scaling by ``s``: ``p' = s Rz(θ) p``; boxes
  rotate and scale alike. The calibration becomes ``Tr' = [R_tr Rz(θ)ᵀ | s t]`` and
  ``P2' = [M | s p4]`` — still a rigid extrinsic — and projects ``p'`` where ``Tr, P2`` projected
  ``p``: camera coordinates scale by ``s``, which the perspective division removes.
- Horizontal flip: the image is mirrored (``u' = W-1-u``), the point cloud mirrored across the
  LiDAR x–z plane (``y' = -y``, ``yaw' = -yaw``), and with ``G = diag(-1, 1, 1)`` (camera) and
  ``F = diag(1, -1, 1)`` (LiDAR): ``Tr' = G Tr F``, ``R0' = G R0 G``, ``P2' = H P2 G₄`` where ``H``
  is the pixel mirror. 2D boxes mirror; ``alpha' = π - alpha``.
- Photometric jitter (brightness, contrast, saturation, hue) changes pixel values only.

Both the true calibration and ``calib_used`` (possibly noisy) get the same update; a LiDAR-only
frame without calibration (``calib=None``) is rotated and scaled and keeps ``calib=None``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from cod_core.geometry import Calibration, wrap_angle
from cod_core.structures import Frame


@dataclass(frozen=True, kw_only=True)
class PhotometricJitter:
    """Ranges of the colour jitter: factors drawn from ``1 ± value``; hue shift ``± hue_deg``."""

    brightness: float = 0.2
    contrast: float = 0.2
    saturation: float = 0.2
    hue_deg: float = 4.0


@dataclass(frozen=True, kw_only=True)
class AugmentationConfig:
    """What augmentation does to a training frame.

    Attributes:
        rotation: global rotation drawn uniformly from ``[-rotation, rotation]`` radians.
        scale: global scaling factor range.
        flip_prob: probability of the horizontal (image + point cloud) flip.
        photometric: colour jitter, or None.
        seed: base seed; each frame's draw also depends on its id and the epoch.
    """

    rotation: float = np.pi / 4
    scale: tuple[float, float] = (0.95, 1.05)
    flip_prob: float = 0.5
    photometric: PhotometricJitter | None = field(default_factory=PhotometricJitter)
    seed: int = 0


def rotate_scale_calibration(calib: Calibration, angle: float, scale: float) -> Calibration:
    """The calibration that projects ``s Rz(angle) p`` where ``calib`` projected ``p``."""
    c, s = np.cos(angle), np.sin(angle)
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    Tr = calib.Tr_velo_to_cam
    new_tr = np.concatenate([Tr[:, :3] @ Rz.T, scale * Tr[:, 3:4]], axis=1)
    P2 = calib.P2.copy()
    P2[:, 3] *= scale
    return replace(calib, Tr_velo_to_cam=new_tr, P2=P2)


def flip_calibration(calib: Calibration, width: int) -> Calibration:
    """The calibration of the mirrored image and point cloud (see the module docstring)."""
    G = np.diag([-1.0, 1.0, 1.0])
    F = np.diag([1.0, -1.0, 1.0])
    H = np.array([[-1.0, 0.0, width - 1.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    Tr = calib.Tr_velo_to_cam
    new_tr = np.concatenate([G @ Tr[:, :3] @ F, G @ Tr[:, 3:4]], axis=1)
    P2 = H @ calib.P2 @ np.diag([-1.0, 1.0, 1.0, 1.0])
    return replace(calib, Tr_velo_to_cam=new_tr, R0_rect=G @ calib.R0_rect @ G, P2=P2)


def _rotate_scale(frame: Frame, angle: float, scale: float) -> Frame:
    c, s = np.cos(angle), np.sin(angle)
    points = frame.points.copy()
    x, y = points[:, 0].copy(), points[:, 1].copy()
    points[:, 0] = scale * (c * x - s * y)
    points[:, 1] = scale * (s * x + c * y)
    points[:, 2] *= scale
    ann = frame.annotations
    if ann is not None:
        b = np.asarray(ann.boxes3d, np.float64).copy()
        bx, by = b[:, 0].copy(), b[:, 1].copy()
        b[:, 0] = scale * (c * bx - s * by)
        b[:, 1] = scale * (s * bx + c * by)
        b[:, 2] *= scale
        b[:, 3:6] *= scale
        b[:, 6] = wrap_angle(b[:, 6] + angle)
        ann = replace(ann, boxes3d=b.astype(np.float32))
    return replace(
        frame,
        points=points,
        annotations=ann,
        calib=None if frame.calib is None else rotate_scale_calibration(frame.calib, angle, scale),
        calib_used=None
        if frame.calib_used is None
        else rotate_scale_calibration(frame.calib_used, angle, scale),
    )


def _flip_boxes2d(boxes: np.ndarray, width: int) -> np.ndarray:
    out = np.asarray(boxes, np.float32).copy()
    out[:, 0] = width - 1 - boxes[:, 2]
    out[:, 2] = width - 1 - boxes[:, 0]
    return out


def _flip(frame: Frame) -> Frame:
    size = frame.image_size
    if size is None:
        raise ValueError(f"frame {frame.frame_id}: a horizontal flip needs the image size")
    width = size[1]
    points = frame.points.copy()
    points[:, 1] *= -1
    ann = frame.annotations
    if ann is not None:
        b = np.asarray(ann.boxes3d, np.float32).copy()
        b[:, 1] *= -1
        b[:, 6] = -b[:, 6]
        ann = replace(
            ann,
            boxes3d=b,
            boxes2d=_flip_boxes2d(ann.boxes2d, width),
            dontcare_boxes2d=_flip_boxes2d(ann.dontcare_boxes2d, width),
            alpha=np.asarray(wrap_angle(np.pi - np.asarray(ann.alpha, np.float64)), np.float32),
        )
    image = None if frame.image is None else np.ascontiguousarray(frame.image[:, ::-1])
    return replace(
        frame,
        points=points,
        image=image,
        annotations=ann,
        calib=flip_calibration(frame.calib, width),
        calib_used=flip_calibration(frame.calib_used, width),
    )


def photometric_jitter(
    image: np.ndarray, jitter: PhotometricJitter, rng: np.random.Generator
) -> np.ndarray:
    """Brightness, contrast, saturation and hue jitter of an (H, W, 3) uint8 RGB image."""
    img = image.astype(np.float32)
    img *= 1.0 + rng.uniform(-jitter.brightness, jitter.brightness)
    mean = img.mean()
    img = (img - mean) * (1.0 + rng.uniform(-jitter.contrast, jitter.contrast)) + mean
    grey = img @ np.array([0.299, 0.587, 0.114], np.float32)
    img = (img - grey[..., None]) * (
        1.0 + rng.uniform(-jitter.saturation, jitter.saturation)
    ) + grey[..., None]
    out = np.clip(img, 0, 255).astype(np.uint8)
    if jitter.hue_deg > 0:
        hsv = cv2.cvtColor(out, cv2.COLOR_RGB2HSV)
        shift = round(rng.uniform(-jitter.hue_deg, jitter.hue_deg) / 2)  # OpenCV hue: 0..179
        hsv[..., 0] = ((hsv[..., 0].astype(np.int16) + shift) % 180).astype(np.uint8)
        out = cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)
    return out


def augment_frame(frame: Frame, config: AugmentationConfig, rng: np.random.Generator) -> Frame:
    """One random augmentation of ``frame`` drawn from ``rng`` (see the module docstring)."""
    angle = float(rng.uniform(-config.rotation, config.rotation)) if config.rotation > 0 else 0.0
    scale = float(rng.uniform(*config.scale))
    flip = bool(rng.random() < config.flip_prob) and frame.image_size is not None
    out = _rotate_scale(frame, angle, scale) if (angle != 0.0 or scale != 1.0) else frame
    if flip:
        out = _flip(out)
    if config.photometric is not None and out.image is not None:
        out = replace(out, image=photometric_jitter(out.image, config.photometric, rng))
    meta = dict(out.meta)
    meta["augmentation"] = {"rotation": angle, "scale": scale, "flip": flip}
    return replace(out, meta=meta)
