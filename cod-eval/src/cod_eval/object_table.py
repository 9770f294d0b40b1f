"""All objects of many frames concatenated into flat arrays, for vectorized evaluation."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from cod_eval.kitti_objects import KittiObjects

__all__ = ["ObjectTable", "check_same_frames", "within_frame_pairs"]


def check_same_frames(gt: Sequence[KittiObjects], dt: Sequence[KittiObjects]) -> None:
    """Raise ValueError unless ``gt`` and ``dt`` hold the same frames in the same order."""
    if len(gt) != len(dt):
        raise ValueError(f"{len(gt)} ground-truth frames but {len(dt)} result frames")
    for g, d in zip(gt, dt):
        if g.frame_id != d.frame_id:
            raise ValueError(
                f"frame order differs: ground truth {g.frame_id!r} beside result {d.frame_id!r}"
            )


@dataclass(kw_only=True, eq=False)
class ObjectTable:
    """Objects of ``n_frames`` frames, frame by frame in order (N objects in all).

    ``frame`` (N,) int64 is the frame index of each object (non-decreasing); ``names``
    (N,) the lower-cased class names; the other arrays as in :class:`KittiObjects`, with
    ``boxes3d`` (N, 7) camera boxes ``x, y, z, h, w, l, ry``.
    """

    n_frames: int
    frame: np.ndarray
    names: np.ndarray
    truncation: np.ndarray
    occlusion: np.ndarray
    alpha: np.ndarray
    bbox: np.ndarray
    boxes3d: np.ndarray
    score: np.ndarray

    def __len__(self) -> int:
        return int(self.frame.shape[0])

    @classmethod
    def from_frames(cls, frames: Sequence[KittiObjects]) -> ObjectTable:
        """Concatenate frames; ``score`` is zeros for frames without scores (labels)."""
        counts = np.array([len(f) for f in frames], dtype=np.int64)
        n = int(counts.sum())
        if n == 0:
            return cls(
                n_frames=len(frames),
                frame=np.zeros((0,), dtype=np.int64),
                names=np.zeros((0,), dtype=str),
                truncation=np.zeros((0,)),
                occlusion=np.zeros((0,), dtype=np.int64),
                alpha=np.zeros((0,)),
                bbox=np.zeros((0, 4)),
                boxes3d=np.zeros((0, 7)),
                score=np.zeros((0,)),
            )
        names = np.concatenate([f.names for f in frames])
        uniq, inverse = np.unique(names, return_inverse=True)
        lowered = np.array([u.lower() for u in uniq.tolist()], dtype=str)
        location = np.concatenate([f.location for f in frames])
        dims = np.concatenate([f.dimensions for f in frames])
        ry = np.concatenate([f.rotation_y for f in frames])
        scores = [f.score if f.score is not None else np.zeros(len(f)) for f in frames]
        return cls(
            n_frames=len(frames),
            frame=np.repeat(np.arange(len(frames), dtype=np.int64), counts),
            names=lowered[inverse],
            truncation=np.concatenate([f.truncation for f in frames]),
            occlusion=np.concatenate([f.occlusion for f in frames]),
            alpha=np.concatenate([f.alpha for f in frames]),
            bbox=np.concatenate([f.bbox for f in frames]),
            boxes3d=np.concatenate([location, dims, ry[:, None]], axis=1),
            score=np.concatenate(scores),
        )

    def is_class(self, name: str) -> np.ndarray:
        """(N,) bool: the class name equals ``name`` ignoring case (as ``strcasecmp``)."""
        return self.names == name.lower()


def within_frame_pairs(
    frame_a: np.ndarray, frame_b: np.ndarray, n_frames: int
) -> tuple[np.ndarray, np.ndarray]:
    """All index pairs ``(i, j)`` with ``frame_a[i] == frame_b[j]``.

    Both inputs must be non-decreasing. Pairs come ordered by ``i``, then ``j``.
    """
    count_b = np.bincount(frame_b, minlength=n_frames)
    start_b = np.cumsum(count_b) - count_b
    per_a = count_b[frame_a]
    total = int(per_a.sum())
    ia = np.repeat(np.arange(frame_a.shape[0], dtype=np.int64), per_a)
    first = np.cumsum(per_a) - per_a
    offset = np.arange(total, dtype=np.int64) - np.repeat(first, per_a)
    ib = start_b[frame_a][ia] + offset
    return ia, ib
