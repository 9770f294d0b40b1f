"""Reference boxes of LiDAR queries: 3D boxes projected into the network input.

A reference box is normalized cxcywh in the *input* image (``[0, 1]``, what RT-DETR reads),
computed through the sample's ``calib_used`` (possibly noisy): the image branch starts where
the (mis)calibrated projection says the object is and regresses the true box from there.
A box is invalid (``valid`` False, its row a harmless filler, never NaN) when the sample has
no calibration, when the box lies wholly behind the camera or wholly outside the image.
"""

from __future__ import annotations

import torch
from torch import Tensor

from cod_core.geometry import NEAR_PLANE, boxes3d_to_boxes2d, lidar_to_image
from cod_core.rtdetr.box_ops import box_xyxy_to_cxcywh
from cod_core.structures import Batch

__all__ = ["FILLER_BOX", "MIN_BOX_SIZE", "input_pixel_boxes", "reference_boxes"]

#: The row given to an invalid reference box (the decoder masks such queries anyway).
FILLER_BOX = (0.5, 0.5, 0.1, 0.1)
#: Smallest normalized width / height of a valid reference box (keeps inverse sigmoid finite).
MIN_BOX_SIZE = 1e-3


def _original_size(batch: Batch, index: int) -> tuple[int, int] | None:
    height, width = (int(v) for v in batch.original_sizes[index])
    if height > 0 and width > 0:
        return height, width
    calib = batch.calib_used[index]
    return None if calib is None else calib.image_size


def input_pixel_boxes(
    boxes3d: Tensor, batch: Batch, index: int, *, mode: str = "corners", size: float = 0.1
) -> tuple[Tensor, Tensor]:
    """``boxes3d (K, 7)`` LiDAR frame → ``(boxes (K, 4) xyxy input pixels, valid (K,))``.

    ``mode`` ``"corners"``: min/max of the projected corners (near-plane cut, clipped to the
    original image); ``"bottom_centre"``: a square of side ``size`` × the input width/height
    centred on the projected bottom centre, which must lie in front of the camera and inside
    the image. Invalid rows are zeros.
    """
    k = boxes3d.shape[0]
    device = boxes3d.device
    calib = batch.calib_used[index]
    image_size = _original_size(batch, index)
    if calib is None or image_size is None or batch.images is None or k == 0:
        return torch.zeros((k, 4), device=device), torch.zeros(k, dtype=torch.bool, device=device)
    boxes3d = boxes3d.detach().to(torch.float64)
    if mode == "corners":
        boxes2d, valid = boxes3d_to_boxes2d(boxes3d, calib, image_size)
        pixels = batch.boxes_to_input_pixels(boxes2d.float(), index)
    elif mode == "bottom_centre":
        bottom = boxes3d[:, :3].clone()
        bottom[:, 2] -= boxes3d[:, 5] / 2
        uv, depth = lidar_to_image(bottom, calib)
        h, w = image_size
        valid = (
            (depth > NEAR_PLANE)
            & (uv[:, 0] >= 0)
            & (uv[:, 0] < w)
            & (uv[:, 1] >= 0)
            & (uv[:, 1] < h)
        )
        centre = batch.boxes_to_input_pixels(uv.float().repeat(1, 2), index)[:, :2]
        in_h, in_w = batch.images.shape[-2:]
        half = torch.tensor([in_w, in_h], device=device, dtype=torch.float32) * (size / 2)
        pixels = torch.cat([centre - half, centre + half], dim=1)
    else:
        raise ValueError(f"unknown reference box mode {mode!r}; use corners or bottom_centre")
    valid = valid.to(device)
    pixels = torch.where(valid[:, None], pixels.to(device), torch.zeros_like(pixels.to(device)))
    return pixels, valid


def reference_boxes(
    boxes3d: Tensor, batch: Batch, index: int, *, mode: str = "corners", size: float = 0.1
) -> tuple[Tensor, Tensor]:
    """``boxes3d (K, 7)`` → ``(reference (K, 4) normalized input cxcywh, valid (K,))``.

    See :func:`input_pixel_boxes` for the two modes; boxes are clipped to the input image
    (a ``bottom_centre`` square near the border shrinks) and must keep a normalized width
    and height of at least :data:`MIN_BOX_SIZE`.
    """
    pixels, valid = input_pixel_boxes(boxes3d, batch, index, mode=mode, size=size)
    device = pixels.device
    if batch.images is None:
        filler = torch.tensor(FILLER_BOX, device=device).expand(pixels.shape[0], 4)
        return filler.clone(), valid
    in_h, in_w = batch.images.shape[-2:]
    scale = torch.tensor([in_w, in_h, in_w, in_h], dtype=torch.float32, device=device)
    normalized = (pixels / scale).clamp(0.0, 1.0)
    cxcywh = box_xyxy_to_cxcywh(normalized)
    valid = valid & (cxcywh[:, 2] >= MIN_BOX_SIZE) & (cxcywh[:, 3] >= MIN_BOX_SIZE)
    filler = torch.tensor(FILLER_BOX, device=device).expand_as(cxcywh)
    finite = torch.isfinite(cxcywh).all(dim=1)
    valid = valid & finite
    return torch.where(valid[:, None], cxcywh, filler), valid
