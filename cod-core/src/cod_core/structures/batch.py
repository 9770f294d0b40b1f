"""A batch of frames for the models, and :func:`collate` that builds it."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
import torch
import torch.nn.functional as F

from cod_core.geometry.calibration import Calibration
from cod_core.structures.annotations import Annotations
from cod_core.structures.frame import Frame


@dataclass(kw_only=True, eq=False)
class Batch:
    """What every model's ``forward`` reads.

    Attributes:
        frame_ids: B ids.
        points: B tensors (N_i, 4) ``(x, y, z, intensity)`` in the LiDAR frame.
        images: (B, 3, H, W) float in [0, 1] at the preset's input size, or None (LiDAR only).
        image_scale: (B,) factor from original pixels to input pixels (aspect kept).
        image_offset: (B, 2) ``(dx, dy)`` added after scaling (padding is at right and bottom, so 0).
        original_sizes: (B, 2) ``(height, width)`` of the original images.
        calib: B true calibrations (the dataset's own); None for LiDAR-only frames without one.
        calib_used: B calibrations that projections use (true or noisy); None likewise.
        targets: per sample, its :class:`Annotations` as tensors (boxes in LiDAR frame and
            original pixels), or None for a sample whose frame is unlabelled; the whole field is
            None when no sample is labelled. A loss must not be computed over part of a batch
            without saying so: models read targets through :meth:`complete_targets`.
        needs_detections: False when the caller reads only the losses (a training step of the
            engine); a model in training mode may then skip decoding and return empty
            detections. A model in eval mode always decodes, and one that needs another's
            detections (the fusion's LiDAR queries) asks for them whatever this says.
    """

    frame_ids: list[str]
    points: list[torch.Tensor]
    images: torch.Tensor | None
    image_scale: torch.Tensor
    image_offset: torch.Tensor
    original_sizes: torch.Tensor
    calib: list[Calibration | None]
    calib_used: list[Calibration | None]
    targets: list[Annotations | None] | None
    needs_detections: bool = True

    def __len__(self) -> int:
        return len(self.frame_ids)

    @property
    def device(self) -> torch.device:
        return self.image_scale.device

    def to(self, device: torch.device | str) -> Batch:
        """The batch on ``device``."""
        return replace(
            self,
            points=[p.to(device) for p in self.points],
            images=None if self.images is None else self.images.to(device),
            image_scale=self.image_scale.to(device),
            image_offset=self.image_offset.to(device),
            original_sizes=self.original_sizes.to(device),
            targets=None
            if self.targets is None
            else [None if t is None else t.to_tensors(device) for t in self.targets],
        )

    def unlabelled_frames(self) -> list[str]:
        """Ids of the samples without targets (every sample when ``targets`` is None)."""
        if self.targets is None:
            return list(self.frame_ids)
        return [fid for fid, t in zip(self.frame_ids, self.targets, strict=True) if t is None]

    def complete_targets(self, consumer: str) -> list[Annotations] | None:
        """The B targets when every sample has them, None when no sample has (no losses).

        Args:
            consumer: who asks (a model name), for the error message.

        Raises:
            ValueError: only some samples are labelled; naming the unlabelled frames (a loss over
                the labelled ones alone would silently change what the batch trains).
        """
        if self.targets is None:
            return None
        missing = self.unlabelled_frames()
        if len(missing) == len(self):
            return None
        if missing:
            raise ValueError(
                f"{consumer}: frames {', '.join(missing)} have no labels but the other frames of"
                " the batch do; a loss needs every frame of a batch labelled (filter the"
                " unlabelled frames out, or predict without targets)"
            )
        return [t for t in self.targets if t is not None]

    def boxes_to_input_pixels(self, boxes2d: torch.Tensor, index: int) -> torch.Tensor:
        """(K, 4) original-pixel boxes of sample ``index`` → input pixels."""
        offset = self.image_offset[index].repeat(2)
        return boxes2d * self.image_scale[index] + offset

    def boxes_to_original_pixels(self, boxes2d: torch.Tensor, index: int) -> torch.Tensor:
        """(K, 4) input-pixel boxes of sample ``index`` → original pixels."""
        offset = self.image_offset[index].repeat(2)
        return (boxes2d - offset) / self.image_scale[index]


def _resize_image(image: np.ndarray, input_size: tuple[int, int]) -> tuple[torch.Tensor, float]:
    """(H, W, 3) uint8 → (3, H_in, W_in) float in [0, 1], aspect kept, zero-padded right/bottom."""
    h_in, w_in = input_size
    h, w = image.shape[:2]
    scale = min(h_in / h, w_in / w)
    new_h, new_w = max(1, round(h * scale)), max(1, round(w * scale))
    tensor = torch.from_numpy(np.ascontiguousarray(image)).permute(2, 0, 1).float().div_(255.0)
    resized = F.interpolate(
        tensor[None], size=(new_h, new_w), mode="bilinear", antialias=True, align_corners=False
    )[0]
    canvas = torch.zeros((3, h_in, w_in))
    canvas[:, :new_h, :new_w] = resized.clamp_(0.0, 1.0)
    return canvas, scale


def collate(frames: Sequence[Frame], image_size: tuple[int, int] | None) -> Batch:
    """Stack frames into a :class:`Batch`.

    Args:
        frames: frames from a dataset adapter.
        image_size: the model's input ``(height, width)``; each image is resized keeping its aspect
            and padded at the right and bottom. None (or frames without images) gives
            ``images=None``.

    ``targets`` keeps each frame's annotations (None for an unlabelled frame), and is None
    when no frame is labelled.
    """
    if not frames:
        raise ValueError("collate needs at least one frame")
    have_images = [f.image is not None for f in frames]
    if any(have_images) and not all(have_images):
        raise ValueError(
            "collate: some frames have images and some do not: "
            + ", ".join(f.frame_id for f in frames if f.image is None)
        )
    images = None
    scales = [1.0] * len(frames)
    if image_size is not None and all(have_images):
        resized = [_resize_image(f.image, image_size) for f in frames]
        images = torch.stack([r[0] for r in resized])
        scales = [r[1] for r in resized]
    sizes = [f.image_size or (0, 0) for f in frames]
    targets: list[Annotations | None] | None = [
        None if f.annotations is None else f.annotations.to_tensors() for f in frames
    ]
    if all(t is None for t in targets):
        targets = None
    return Batch(
        frame_ids=[f.frame_id for f in frames],
        points=[torch.from_numpy(np.ascontiguousarray(f.points, dtype=np.float32)) for f in frames],
        images=images,
        image_scale=torch.tensor(scales, dtype=torch.float32),
        image_offset=torch.zeros((len(frames), 2)),
        original_sizes=torch.tensor(sizes, dtype=torch.int64),
        calib=[f.calib for f in frames],
        calib_used=[f.calib_used for f in frames],
        targets=targets,
    )
