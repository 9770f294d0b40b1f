"""The final score of a consistent detection, from its 3D score and its image score."""

from __future__ import annotations

from torch import Tensor

from cod_core.fusion.config import SCORE_MODES

__all__ = ["combine_scores"]


def combine_scores(lidar: Tensor, image: Tensor, mode: str = "geometric_mean") -> Tensor:
    """``lidar (K,)`` and ``image (K,)`` scores in ``[0, 1]`` → ``(K,)``.

    ``"geometric_mean"``: ``sqrt(lidar · image)`` (high only when both branches agree);
    ``"image"``: the image score; ``"lidar"``: the 3D score.
    """
    if mode == "geometric_mean":
        return (lidar.clamp(0.0, 1.0) * image.clamp(0.0, 1.0)).sqrt()
    if mode == "image":
        return image.clone()
    if mode == "lidar":
        return lidar.clone()
    raise ValueError(f"unknown score combination {mode!r}; choose one of {', '.join(SCORE_MODES)}")
