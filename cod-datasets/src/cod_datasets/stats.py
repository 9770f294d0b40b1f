"""``cod data stats``: objects per class, per KITTI difficulty and per distance, as rich tables.

Difficulty follows the official devkit (the tables of :mod:`cod_eval.kitti_classes`): easy =
2D height > 40 px, occlusion ≤ 0, truncation ≤ 0.15; moderate = > 25 px, ≤ 1, ≤ 0.3; hard =
> 25 px, ≤ 2, ≤ 0.5. Each object is counted once, at
the easiest level it meets (KITTI's levels are nested: hard includes moderate includes easy);
"none" means it meets no level. Distance is measured in the ground plane from the LiDAR.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from cod_datasets.frame_sequence import FrameSequence
from cod_eval.kitti_classes import MAX_OCCLUSION, MAX_TRUNCATION, MIN_HEIGHT

DIFFICULTIES = ("easy", "moderate", "hard", "none")
DISTANCE_BINS = (0.0, 20.0, 40.0, 60.0, 80.0, float("inf"))
_LEVELS = tuple(zip(MIN_HEIGHT, MAX_OCCLUSION, MAX_TRUNCATION))


def difficulty(height: np.ndarray, occlusion: np.ndarray, truncation: np.ndarray) -> np.ndarray:
    """(M,) index into :data:`DIFFICULTIES` of the easiest KITTI level each object meets."""
    out = np.full(len(height), 3, np.int64)
    for level in reversed(range(3)):
        min_h, max_occ, max_trunc = _LEVELS[level]
        # The devkit keeps a ground-truth box when its height is strictly greater than MIN_HEIGHT.
        ok = (height > min_h) & (occlusion <= max_occ) & (truncation <= max_trunc)
        out[ok] = level
    return out


def distance_bin_names() -> list[str]:
    edges = DISTANCE_BINS
    return [
        f"{edges[i]:.0f}–{edges[i + 1]:.0f} m"
        if np.isfinite(edges[i + 1])
        else f"≥ {edges[i]:.0f} m"
        for i in range(len(edges) - 1)
    ]


@dataclass(kw_only=True)
class DatasetStats:
    """Counts over a dataset's labels."""

    frames: int = 0
    per_class: Counter = field(default_factory=Counter)
    difficulty: dict[str, Counter] = field(default_factory=dict)
    distance: dict[str, Counter] = field(default_factory=dict)
    dontcare: int = 0


def collect_stats(dataset: FrameSequence) -> DatasetStats:
    """Read every frame's labels (not its points or image) and count."""
    stats = DatasetStats()
    bins = distance_bin_names()
    for frame_id in dataset.frame_ids:
        ann = dataset.load_annotations(frame_id)
        stats.frames += 1
        if ann is None:
            continue
        boxes2d = np.asarray(ann.boxes2d)
        level = difficulty(
            boxes2d[:, 3] - boxes2d[:, 1], np.asarray(ann.occlusion), np.asarray(ann.truncation)
        )
        boxes = np.asarray(ann.boxes3d)
        dist = np.hypot(boxes[:, 0], boxes[:, 1])
        which = np.clip(np.searchsorted(DISTANCE_BINS, dist, side="right") - 1, 0, len(bins) - 1)
        stats.dontcare += len(ann.dontcare_boxes2d)
        for i, name in enumerate(ann.names):
            stats.per_class[name] += 1
            stats.difficulty.setdefault(name, Counter())[DIFFICULTIES[level[i]]] += 1
            stats.distance.setdefault(name, Counter())[bins[which[i]]] += 1
    return stats


def stats_tables(stats: DatasetStats, title: str) -> list:
    """Rich tables: per class with difficulty columns, and per class with distance columns."""
    from rich.table import Table

    names = sorted(stats.per_class, key=lambda n: -stats.per_class[n])
    first = Table(
        title=f"{title}: {stats.frames} frames, {sum(stats.per_class.values())} objects, "
        f"{stats.dontcare} DontCare regions"
    )
    first.add_column("class")
    first.add_column("objects", justify="right")
    first.add_column("per frame", justify="right")
    for level in DIFFICULTIES:
        first.add_column(level, justify="right")
    for name in names:
        counts = stats.difficulty[name]
        first.add_row(
            name,
            str(stats.per_class[name]),
            f"{stats.per_class[name] / max(stats.frames, 1):.2f}",
            *(str(counts.get(level, 0)) for level in DIFFICULTIES),
        )
    second = Table(title="objects per distance from the LiDAR")
    second.add_column("class")
    bins = distance_bin_names()
    for b in bins:
        second.add_column(b, justify="right")
    for name in names:
        counts = stats.distance[name]
        second.add_row(name, *(str(counts.get(b, 0)) for b in bins))
    return [first, second]
