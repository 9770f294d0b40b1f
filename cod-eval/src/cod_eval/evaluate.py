"""Evaluation entry points: from folders on disk, or frame by frame from memory.

- :func:`evaluate_kitti` / :func:`evaluate_cp` read a KITTI label folder and a result folder
  (``RESULT_DIR`` itself or its ``data/``), optionally restricted to a split file.
- :class:`KittiEvaluator` / :class:`CPEvaluator` collect frames with ``process(gt, dt)``
  and compute with ``evaluate()`` (for a training or prediction loop); across ranks,
  ``state()`` is gathered and ``merge(states)`` joins them (see :class:`_FrameCollector`).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cod_eval.consistency import evaluate_cp_frames
from cod_eval.kitti_classes import DEFAULT_CLASSES, METRICS
from cod_eval.kitti_dirs import load_kitti_dirs
from cod_eval.kitti_objects import KittiObjects
from cod_eval.kitti_protocol import evaluate_kitti_frames
from cod_eval.results import CPResult, KittiResult

__all__ = ["CPEvaluator", "EvaluatorState", "KittiEvaluator", "evaluate_cp", "evaluate_kitti"]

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


@dataclass(frozen=True, kw_only=True, eq=False)
class EvaluatorState:
    """The frames one evaluator collected, with its settings: picklable (strings, tuples and
    numpy arrays only), for ``torch.distributed.all_gather_object``.

    ``evaluator`` names the class (``"KittiEvaluator"`` / ``"CPEvaluator"``), ``settings``
    its constructor arguments, ``gt`` and ``dt`` the processed frames in order.
    """

    evaluator: str
    settings: tuple[tuple[str, Any], ...]
    gt: tuple[KittiObjects, ...]
    dt: tuple[KittiObjects, ...]


class _FrameCollector(ABC):
    """Frame collection shared by the evaluators, with the gather seam for several ranks.

    Distributed evaluation (what the engine does; cod-eval itself never imports torch)::

        evaluator.process(gt, dt)  # on every rank, for the rank's frames
        states = [None] * world_size
        torch.distributed.all_gather_object(states, evaluator.state())
        if rank == 0:
            evaluator.merge(states)  # own state included: a frame id is kept once
            result = evaluator.evaluate()
    """

    def __init__(self) -> None:
        self._gt: list[KittiObjects] = []
        self._dt: list[KittiObjects] = []

    @abstractmethod
    def _settings(self) -> tuple[tuple[str, Any], ...]:
        """The constructor arguments, as ``(name, value)`` pairs (compared by :meth:`merge`)."""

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

    def state(self) -> EvaluatorState:
        """The collected frames and the settings, picklable (see :class:`EvaluatorState`)."""
        return EvaluatorState(
            evaluator=type(self).__name__,
            settings=self._settings(),
            gt=tuple(self._gt),
            dt=tuple(self._dt),
        )

    def merge(self, states: Iterable[EvaluatorState]) -> None:
        """Join the frames of ``states`` (e.g. every rank's :meth:`state`) with those held,
        keep one frame per ``frame_id`` and order the frames by ``frame_id``.

        Repeats are dropped (the first one is kept): a distributed sampler pads the last
        round with repeated frames, and the own state may be among ``states``. A state of
        another evaluator class or with other settings is a ValueError.
        """
        pairs: dict[str, tuple[KittiObjects, KittiObjects]] = {}
        for g, d in zip(self._gt, self._dt):
            pairs.setdefault(g.frame_id, (g, d))
        for state in states:
            if state.evaluator != type(self).__name__ or state.settings != self._settings():
                raise ValueError(
                    f"cannot merge the state of a {state.evaluator} {dict(state.settings)} "
                    f"into a {type(self).__name__} {dict(self._settings())}"
                )
            for g, d in zip(state.gt, state.dt):
                pairs.setdefault(g.frame_id, (g, d))
        ordered = [pairs[frame_id] for frame_id in sorted(pairs)]
        self._gt = [g for g, _ in ordered]
        self._dt = [d for _, d in ordered]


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

    def _settings(self) -> tuple[tuple[str, Any], ...]:
        return (("classes", self.classes), ("metrics", self.metrics), ("overlaps", self.overlaps))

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

    def _settings(self) -> tuple[tuple[str, Any], ...]:
        return (
            ("classes", self.classes),
            ("iou_3d", self.iou_3d),
            ("iou_2d", self.iou_2d),
            ("score_threshold", self.score_threshold),
            ("difficulty", self.difficulty),
        )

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
