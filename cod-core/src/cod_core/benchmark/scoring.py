"""Scoring one prediction folder with cod-eval: KITTI AP (strict and loose overlaps), CP and the
class confusion (:func:`cod_eval.class_confusion`).

Strict overlaps are the KITTI benchmark's (Car 0.7 for bbox, BEV and 3D; Pedestrian and Cyclist
0.5); loose ones keep the bbox overlaps and lower BEV/3D to Car 0.5, Pedestrian/Cyclist 0.25
(the "3D AP at IoU 0.5" of the floors). All AP numbers are R40, in percent.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cod_core.benchmark.plan import CLASS_NAMES
from cod_eval import (
    CPResult,
    KittiResult,
    class_confusion,
    evaluate_cp_frames,
    evaluate_kitti_frames,
    load_kitti_dirs,
)

DIFFICULTY_INDEX = {"easy": 0, "moderate": 1, "hard": 2}


@dataclass(kw_only=True, eq=False)
class PredictionScores:
    """cod-eval's results for one prediction folder (``confusion``: the dict of
    :func:`cod_eval.class_confusion`)."""

    strict: KittiResult
    loose: KittiResult
    cp: CPResult
    confusion: dict[str, Any]

    def to_dict(self) -> dict[str, Any]:
        return {
            "kitti_strict": self.strict.to_dict(),
            "kitti_loose": self.loose.to_dict(),
            "cp": self.cp.to_dict(),
            "class_confusion": self.confusion,
        }


def ground_truth_location(
    prediction_dir: Path, data_root: Path, split: str
) -> tuple[Path, Path | None]:
    """``(label folder, split file or None)`` the prediction is scored against.

    ``cod predict`` writes ``label_2`` beside its results for a dataset not stored as KITTI
    (DAIR-V2X-I): then those labels are the ground truth, in the frame its results use.
    Otherwise the KITTI root's ``training/label_2`` restricted to ``ImageSets/<split>.txt``.
    """
    written = prediction_dir / "label_2"
    if written.is_dir():
        return written, None
    split_file = data_root / "ImageSets" / f"{split}.txt"
    return data_root / "training" / "label_2", split_file if split_file.is_file() else None


def score_prediction(
    *, prediction_dir: Path, gt_dir: Path, split_file: Path | None
) -> PredictionScores:
    """KITTI AP (bbox, BEV, 3D, AOS; strict and loose), CP (3D IoU 0.5, 2D IoU 0.5) and the
    class confusion (3D IoU 0.25, any class)."""
    loaded = load_kitti_dirs(gt_dir, prediction_dir, split=split_file)
    common = {
        "frames_without_results": len(loaded.missing_results),
        "messages": loaded.messages,
    }
    kitti = {
        overlaps: evaluate_kitti_frames(
            loaded.gt, loaded.dt, classes=CLASS_NAMES, overlaps=overlaps, **common
        )
        for overlaps in ("strict", "loose")
    }
    cp = evaluate_cp_frames(
        loaded.gt, loaded.dt, classes=CLASS_NAMES, iou_3d=0.5, iou_2d=0.5, **common
    )
    return PredictionScores(
        strict=kitti["strict"],
        loose=kitti["loose"],
        cp=cp,
        confusion=class_confusion(loaded.gt, loaded.dt, classes=CLASS_NAMES),
    )


def ap_value(
    scores: dict[str, Any],
    class_name: str,
    metric: str,
    difficulty: str = "moderate",
    *,
    overlaps: str = "strict",
) -> float | None:
    """One AP R40 number (percent) from a :meth:`PredictionScores.to_dict` dict; ``class_name``
    ``"mAP"`` gives the mean over the classes. None when the devkit did not evaluate it."""
    kitti = scores[f"kitti_{overlaps}"]
    entry = kitti["mAP"][metric] if class_name == "mAP" else kitti["kitti"][class_name][metric]
    values = entry["R40"]
    return None if values is None else float(values[DIFFICULTY_INDEX[difficulty]])


def cp_value(scores: dict[str, Any], class_name: str) -> float:
    """CP (percent) of one class from a :meth:`PredictionScores.to_dict` dict."""
    return float(scores["cp"]["cp"][class_name]["cp"])
