"""Typed evaluation results with ``to_dict()`` (the stable JSON shape, numbers in percent)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cod_eval.kitti_classes import DIFFICULTIES

__all__ = ["CPClassResult", "CPResult", "KittiResult", "MetricAP", "PRCurve"]

N_SAMPLE_PTS = 41


@dataclass(kw_only=True, frozen=True, eq=False)
class PRCurve:
    """One class × metric × difficulty: the devkit's 41-point interpolated curve.

    ``precision`` (41,) is precision (for ``aos``: orientation similarity), already
    replaced by its running maximum towards higher recall; ``recall`` (41,) the recall at
    the same thresholds; ``thresholds`` (K <= 41,) the score thresholds; ``n_gt`` the number
    of ground-truth objects that count for recall.
    """

    precision: np.ndarray
    recall: np.ndarray
    thresholds: np.ndarray
    n_gt: int

    @property
    def ap_r11(self) -> float:
        """Mean of precision at recall 0, 0.1, …, 1 (points 0, 4, …, 40), percent."""
        return float(self.precision[0::4].sum() / 11.0 * 100.0)

    @property
    def ap_r40(self) -> float:
        """Mean of precision at recall 1/40, …, 1 (points 1…40), percent."""
        return float(self.precision[1:].sum() / 40.0 * 100.0)


@dataclass(kw_only=True, frozen=True, eq=False)
class MetricAP:
    """AP of one class and metric for easy, moderate and hard.

    ``curves`` is None when the devkit would not evaluate the metric: detections of the
    class exist but none provides it (bbox x1 < 0, 3D fields -1000 or sizes <= 0), or, for
    ``aos``, some detection has alpha = -10.
    """

    class_name: str
    metric: str
    min_overlap: float
    curves: tuple[PRCurve, PRCurve, PRCurve] | None
    reason: str | None = None

    @property
    def evaluated(self) -> bool:
        return self.curves is not None

    @property
    def r11(self) -> list[float] | None:
        return None if self.curves is None else [c.ap_r11 for c in self.curves]

    @property
    def r40(self) -> list[float] | None:
        return None if self.curves is None else [c.ap_r40 for c in self.curves]


def _mean(rows: list[list[float] | None]) -> list[float] | None:
    rows = [r for r in rows if r is not None]
    if not rows:
        return None
    return [float(v) for v in np.mean(np.array(rows), axis=0)]


@dataclass(kw_only=True, eq=False)
class KittiResult:
    """KITTI object AP for ``classes`` × ``metrics`` × easy/moderate/hard, R11 and R40."""

    classes: tuple[str, ...]
    metrics: tuple[str, ...]
    overlaps: str
    ap: dict[str, dict[str, MetricAP]]
    n_frames: int
    frames_without_results: int = 0
    messages: list[str] = field(default_factory=list)
    #: per class, [easy, moderate, hard]: the ground-truth objects that count for recall
    ground_truth: dict[str, list[int]] = field(default_factory=dict)

    def get(self, class_name: str, metric: str) -> MetricAP:
        return self.ap[class_name][metric]

    def mean_ap(self, metric: str, variant: str = "R40") -> list[float] | None:
        """Mean over the evaluated classes of [easy, moderate, hard] (percent)."""
        attr = "r11" if variant.upper() == "R11" else "r40"
        return _mean([getattr(self.ap[c][metric], attr) for c in self.classes])

    def to_dict(self) -> dict[str, Any]:
        kitti: dict[str, Any] = {}
        for c in self.classes:
            kitti[c] = {
                m: {"R11": self.ap[c][m].r11, "R40": self.ap[c][m].r40} for m in self.metrics
            }
        return {
            "kitti": kitti,
            "mAP": {
                m: {"R11": self.mean_ap(m, "R11"), "R40": self.mean_ap(m, "R40")}
                for m in self.metrics
            },
            "settings": {
                "protocol": "KITTI object (evaluate_object.cpp)",
                "classes": list(self.classes),
                "metrics": list(self.metrics),
                "difficulties": list(DIFFICULTIES),
                "overlaps": self.overlaps,
                "min_overlap": {
                    c: {m: self.ap[c][m].min_overlap for m in self.metrics} for c in self.classes
                },
                "units": "percent",
                "frames": self.n_frames,
                "frames_without_results": self.frames_without_results,
                "ground_truth": {c: list(n) for c, n in self.ground_truth.items()},
                "not_evaluated": {
                    f"{c}/{m}": self.ap[c][m].reason
                    for c in self.classes
                    for m in self.metrics
                    if not self.ap[c][m].evaluated
                },
                "messages": list(self.messages),
            },
        }


@dataclass(kw_only=True, frozen=True)
class CPClassResult:
    """Consistency Precision counts of one class.

    ``gt`` ground-truth objects, ``results`` result lines considered (score threshold
    applied), ``matched_3d`` Hungarian 3D matches, ``tcd`` true consistent detections.
    ``cp`` = 100 · tcd / gt; ``consistency_rate`` = 100 · tcd / results (precision form).
    """

    class_name: str
    gt: int
    results: int
    matched_3d: int
    tcd: int

    @property
    def cp(self) -> float:
        return 100.0 * self.tcd / self.gt if self.gt else 0.0

    @property
    def consistency_rate(self) -> float:
        return 100.0 * self.tcd / self.results if self.results else 0.0

    def to_dict(self) -> dict[str, Any]:
        return {
            "cp": self.cp,
            "tcd": self.tcd,
            "gt": self.gt,
            "matched_3d": self.matched_3d,
            "results": self.results,
            "consistency_rate": self.consistency_rate,
        }


@dataclass(kw_only=True, eq=False)
class CPResult:
    """Consistency Precision per class, with the thresholds it was computed with."""

    classes: tuple[str, ...]
    per_class: dict[str, CPClassResult]
    iou_3d: float
    iou_2d: float
    score_threshold: float | None
    difficulty: str | None
    n_frames: int
    frames_without_results: int = 0
    messages: list[str] = field(default_factory=list)

    def __getitem__(self, class_name: str) -> CPClassResult:
        return self.per_class[class_name]

    def to_dict(self) -> dict[str, Any]:
        return {
            "cp": {c: self.per_class[c].to_dict() for c in self.classes},
            "settings": {
                "iou_3d": self.iou_3d,
                "iou_2d": self.iou_2d,
                "score_threshold": self.score_threshold,
                "difficulty": self.difficulty,
                "units": "percent for cp and consistency_rate, counts otherwise",
                "frames": self.n_frames,
                "frames_without_results": self.frames_without_results,
                "messages": list(self.messages),
            },
        }
