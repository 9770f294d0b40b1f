"""Evaluation entry points: from folders on disk, or frame by frame from memory.

- :func:`evaluate_kitti` / :func:`evaluate_cp` read a KITTI label folder and a result folder
  (``RESULT_DIR`` itself or its ``data/``), optionally restricted to a split file.
- :class:`KittiEvaluator` / :class:`CPEvaluator` collect frames with ``process(gt, dt)``
  and compute with ``evaluate()`` (for a training or prediction loop).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

from cod_eval.consistency import evaluate_cp_frames
from cod_eval.kitti_classes import DEFAULT_CLASSES, METRICS
from cod_eval.kitti_dirs import load_kitti_dirs
from cod_eval.kitti_format import KittiObjects
from cod_eval.kitti_protocol import evaluate_kitti_frames
from cod_eval.results import CPResult, KittiResult

__all__ = ["CPEvaluator", "KittiEvaluator", "evaluate_cp", "evaluate_kitti"]

Progress = Callable[[int, int], None]


def evaluate_kitti(
    gt_dir: str | Path,
    result_dir: str | Path,
    *,
    split: str | Path | None = None,
    classes: Sequence[str] = DEFAULT_CLASSES,
    metrics: Sequence[str] = METRICS,
    overlaps: str = "strict",
    on_frame: Progress | None = None,
) -> KittiResult:
    """KITTI AP of the results in ``result_dir`` against the labels in ``gt_dir``."""
    loaded = load_kitti_dirs(gt_dir, result_dir, split=split, on_frame=on_frame)
    return evaluate_kitti_frames(
        loaded.gt,
        loaded.dt,
        classes=classes,
        metrics=metrics,
        overlaps=overlaps,
        frames_without_results=len(loaded.missing_results),
        messages=loaded.messages,
    )


def evaluate_cp(
    gt_dir: str | Path,
    result_dir: str | Path,
    *,
    split: str | Path | None = None,
    classes: Sequence[str] = DEFAULT_CLASSES,
    iou_3d: float = 0.5,
    iou_2d: float = 0.5,
    score_threshold: float | None = None,
    difficulty: str | None = None,
    on_frame: Progress | None = None,
) -> CPResult:
    """Consistency Precision of the results in ``result_dir`` against ``gt_dir``."""
    loaded = load_kitti_dirs(gt_dir, result_dir, split=split, on_frame=on_frame)
    return evaluate_cp_frames(
        loaded.gt,
        loaded.dt,
        classes=classes,
        iou_3d=iou_3d,
        iou_2d=iou_2d,
        score_threshold=score_threshold,
        difficulty=difficulty,
        frames_without_results=len(loaded.missing_results),
        messages=loaded.messages,
    )


class _FrameCollector:
    def __init__(self) -> None:
        self._gt: list[KittiObjects] = []
        self._dt: list[KittiObjects] = []

    def process(self, gt: KittiObjects, dt: KittiObjects) -> None:
        """Add one frame: its ground truth and its results (same ``frame_id``)."""
        if gt.frame_id != dt.frame_id:
            raise ValueError(f"ground truth {gt.frame_id!r} given with result {dt.frame_id!r}")
        self._gt.append(gt)
        self._dt.append(dt)

    def reset(self) -> None:
        self._gt.clear()
        self._dt.clear()

    def __len__(self) -> int:
        return len(self._gt)


class KittiEvaluator(_FrameCollector):
    """Collects frames with ``process(gt, dt)``; ``evaluate()`` returns a :class:`KittiResult`."""

    def __init__(
        self,
        *,
        classes: Sequence[str] = DEFAULT_CLASSES,
        metrics: Sequence[str] = METRICS,
        overlaps: str = "strict",
    ) -> None:
        super().__init__()
        self.classes = tuple(classes)
        self.metrics = tuple(metrics)
        self.overlaps = overlaps

    def evaluate(self) -> KittiResult:
        return evaluate_kitti_frames(
            self._gt, self._dt, classes=self.classes, metrics=self.metrics, overlaps=self.overlaps
        )


class CPEvaluator(_FrameCollector):
    """Collects frames with ``process(gt, dt)``; ``evaluate()`` returns a :class:`CPResult`."""

    def __init__(
        self,
        *,
        classes: Sequence[str] = DEFAULT_CLASSES,
        iou_3d: float = 0.5,
        iou_2d: float = 0.5,
        score_threshold: float | None = None,
        difficulty: str | None = None,
    ) -> None:
        super().__init__()
        self.classes = tuple(classes)
        self.iou_3d = iou_3d
        self.iou_2d = iou_2d
        self.score_threshold = score_threshold
        self.difficulty = difficulty

    def evaluate(self) -> CPResult:
        return evaluate_cp_frames(
            self._gt,
            self._dt,
            classes=self.classes,
            iou_3d=self.iou_3d,
            iou_2d=self.iou_2d,
            score_threshold=self.score_threshold,
            difficulty=self.difficulty,
        )
