"""The RT-DETR model: backbone -> hybrid encoder -> decoder. Composition only."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from torch import Tensor, nn

from .backbone import PResNet
from .decoder import RTDETRDecoder
from .encoder import HybridEncoder
from .outputs import ExtraQueries, RTDETROutput
from .repvgg import RepVGGBlock
from .targets import as_detection_targets

__all__ = ["RTDETR", "RTDETRInputError"]


class RTDETRInputError(ValueError):
    """The images given to RT-DETR have the wrong shape, type or size."""


class RTDETR(nn.Module):
    """RT-DETR (Zhao et al., "DETRs Beat YOLOs on Real-time Object Detection", CVPR 2024).

    ``forward(images, targets=None, extra=None) -> RTDETROutput`` is
    ``decode(encode(images), targets, extra, image_size=(H, W))``; the two steps are public so
    that query content can depend on the image features.

    Args:
        images: ``(B, 3, H, W)`` float RGB in ``[0, 1]`` (no mean/std normalization, as in
            RT-DETR), ``H`` and ``W`` divisible by 32.
        targets: per image either a dict ``{"boxes", "labels"}`` or an object with those
            attributes: ``boxes (M, 4)`` normalized cxcywh in the input image (``[0, 1]``),
            ``labels (M,)`` class indices in ``[0, num_classes)``; ``M`` may be 0. Needed in
            training for the denoising queries and the loss; ignored in eval mode except for
            validation.
        extra: :class:`ExtraQueries` — query groups from outside (reference boxes ``(B, Q, 4)``
            normalized cxcywh, content ``(B, Q, hidden_dim)``, optional valid mask ``(B, Q)``,
            attention policy ``"separate" | "joint" | "extra_sees_topk"``). Their predictions
            come back in ``RTDETROutput.extra`` in the caller's order.

    Returns :class:`RTDETROutput`: top-k predictions ``logits (B, K, C)``, ``boxes (B, K, 4)``
    (last layer), every layer, the encoder proposals, denoising groups (training) and the
    extra queries. Use :class:`RTDETRCriterion` for the loss and :class:`RTDETRPostProcessor`
    for detections in input pixels.
    """

    def __init__(
        self,
        *,
        num_classes: int,
        hidden_dim: int,
        backbone: dict[str, Any],
        encoder: dict[str, Any],
        decoder: dict[str, Any],
        input_size: Sequence[int] = (640, 640),
    ) -> None:
        super().__init__()
        self.num_classes = num_classes
        self.hidden_dim = hidden_dim
        self.input_size = (int(input_size[0]), int(input_size[1]))
        self.variant = "custom"  # set by build_rtdetr
        self.config: dict[str, Any] = {}  # the resolved preset, set by build_rtdetr
        self.backbone = PResNet(**backbone)
        self.encoder = HybridEncoder(
            in_channels=self.backbone.out_channels,
            feat_strides=self.backbone.out_strides,
            hidden_dim=hidden_dim,
            **encoder,
        )
        self.decoder = RTDETRDecoder(
            num_classes=num_classes,
            in_channels=[hidden_dim] * len(self.backbone.out_channels),
            hidden_dim=hidden_dim,
            **decoder,
        )

    def _check_images(self, images: Tensor) -> None:
        if not isinstance(images, Tensor) or images.ndim != 4 or images.shape[1] != 3:
            shape = tuple(images.shape) if isinstance(images, Tensor) else type(images).__name__
            raise RTDETRInputError(f"RT-DETR expects images (B, 3, H, W), got {shape}")
        if not images.is_floating_point():
            raise RTDETRInputError(f"RT-DETR expects float images in [0, 1], got {images.dtype}")
        h, w = images.shape[-2:]
        if h % 32 or w % 32:
            raise RTDETRInputError(f"RT-DETR input H and W must be divisible by 32, got {h}×{w}")

    def encode(self, images: Tensor) -> list[Tensor]:
        """Backbone + hybrid encoder: ``images (B, 3, H, W)`` → one feature map per level,
        ``(B, hidden_dim, H / s, W / s)`` for the strides ``s`` of the backbone (finest first).

        The maps are the image memory the decoder reads; a caller (COD's query builder) may
        also sample them before :meth:`decode`.
        """
        self._check_images(images)
        return self.encoder(self.backbone(images))

    def decode(
        self,
        feats: list[Tensor],
        targets: Sequence[Any] | None = None,
        extra: ExtraQueries | None = None,
        *,
        image_size: tuple[int, int],
    ) -> RTDETROutput:
        """Decoder on the maps of :meth:`encode`; ``image_size`` is the input ``(H, W)``.

        ``targets`` and ``extra`` as for :meth:`forward`.
        """
        checked = None
        if targets is not None:
            checked = as_detection_targets(
                targets,
                batch_size=feats[0].shape[0],
                num_classes=self.num_classes,
                device=feats[0].device,
            )
        return self.decoder(feats, checked, extra, image_size=image_size)

    def forward(
        self,
        images: Tensor,
        targets: Sequence[Any] | None = None,
        extra: ExtraQueries | None = None,
    ) -> RTDETROutput:
        """:meth:`encode` then :meth:`decode`."""
        feats = self.encode(images)
        size = (int(images.shape[-2]), int(images.shape[-1]))
        return self.decode(feats, targets, extra, image_size=size)

    def fuse_repvgg(self) -> RTDETR:
        """Fuse every RepVGG block for inference (call in eval mode; irreversible)."""
        for module in self.modules():
            if isinstance(module, RepVGGBlock):
                module.fuse()
        return self
