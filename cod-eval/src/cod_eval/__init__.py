"""cod-eval: KITTI object AP (the official devkit protocol) and Consistency Precision.

Depends on numpy, scipy, click and rich only (matplotlib for the ``plot`` extra); never torch.

Public API
----------
Evaluation, from folders::

    evaluate_kitti(gt_dir, result_dir, *, split=None, classes=("Car", "Pedestrian",
                   "Cyclist"), metrics=("bbox", "bev", "3d", "aos"), overlaps="strict")
        -> KittiResult
    evaluate_cp(gt_dir, result_dir, *, split=None, classes=..., iou_3d=0.5, iou_2d=0.5,
                score_threshold=None, difficulty=None) -> CPResult

and from parsed frames in memory (two equally long lists, same ``frame_id`` order)::

    evaluate_kitti_frames(gt: Sequence[KittiObjects], dt: Sequence[KittiObjects], ...)
    evaluate_cp_frames(gt, dt, ...)
    KittiEvaluator(...).process(gt, dt) ... .evaluate();  CPEvaluator likewise
    across ranks: ev.state() (picklable EvaluatorState) gathered with
    torch.distributed.all_gather_object, then ev.merge(states) on rank 0

Data: :class:`KittiObjects` (one frame: names, truncation, occlusion, alpha, bbox (N, 4),
dimensions (N, 3) h/w/l, location (N, 3) camera bottom centre, rotation_y, score or None),
:func:`read_kitti_file`, :func:`format_kitti_lines`, :func:`write_kitti_file` (the one
KITTI parser and writer, also used by cod-datasets; see :mod:`cod_eval.kitti_format`),
:func:`write_text_atomic` / :func:`write_bytes_atomic` (the one atomic writer),
:class:`KittiFormatError` (a ValueError naming file and line), :class:`NoResultsWarning`
(no frame has a result file), :func:`load_kitti_dirs` (both folders into frame lists).

IoU: :func:`iou_2d` ((N, 4) × (M, 4)), :func:`iou_bev` and :func:`iou_3d` ((N, 7) × (M, 7)
camera boxes ``x, y, z, h, w, l, ry``), and the row-wise ``*_paired`` variants.

Results: :class:`KittiResult` (``.ap[cls][metric].r11 / .r40`` → [easy, moderate, hard]
in percent, ``.mean_ap(metric)``, ``.to_dict()``), :class:`CPResult` (``[cls].cp``,
``.tcd``, ``.gt``, ``.matched_3d``, ``.results``, ``.consistency_rate``; ``.to_dict()``),
:func:`class_confusion` (per ground-truth class: objects found under their own class, under
another class, or missed; a plain dict).
Reports: :func:`write_json`, :func:`write_markdown`, :func:`kitti_tables`, :func:`cp_tables`.
"""

from __future__ import annotations

__version__ = "0.1.0"

from cod_eval.atomic import write_bytes_atomic, write_text_atomic
from cod_eval.class_confusion import class_confusion
from cod_eval.consistency import evaluate_cp_frames
from cod_eval.evaluate import (
    CPEvaluator,
    EvaluatorState,
    KittiEvaluator,
    evaluate_cp,
    evaluate_kitti,
)
from cod_eval.iou import (
    iou_2d,
    iou_2d_paired,
    iou_3d,
    iou_3d_paired,
    iou_bev,
    iou_bev_paired,
)
from cod_eval.kitti_classes import DEFAULT_CLASSES, METRICS, SUPPORTED_CLASSES
from cod_eval.kitti_dirs import NoResultsWarning, load_kitti_dirs, read_split
from cod_eval.kitti_format import (
    KittiFormatError,
    KittiObjects,
    format_kitti_lines,
    read_kitti_file,
    write_kitti_file,
)
from cod_eval.kitti_protocol import evaluate_kitti_frames
from cod_eval.report import cp_tables, kitti_tables, write_json, write_markdown
from cod_eval.results import CPClassResult, CPResult, KittiResult, MetricAP, PRCurve

__all__ = [
    "DEFAULT_CLASSES",
    "METRICS",
    "SUPPORTED_CLASSES",
    "CPClassResult",
    "CPEvaluator",
    "CPResult",
    "EvaluatorState",
    "KittiEvaluator",
    "KittiFormatError",
    "KittiObjects",
    "KittiResult",
    "MetricAP",
    "NoResultsWarning",
    "PRCurve",
    "__version__",
    "class_confusion",
    "cp_tables",
    "evaluate_cp",
    "evaluate_cp_frames",
    "evaluate_kitti",
    "evaluate_kitti_frames",
    "format_kitti_lines",
    "iou_2d",
    "iou_2d_paired",
    "iou_3d",
    "iou_3d_paired",
    "iou_bev",
    "iou_bev_paired",
    "kitti_tables",
    "load_kitti_dirs",
    "read_kitti_file",
    "read_split",
    "write_bytes_atomic",
    "write_json",
    "write_kitti_file",
    "write_markdown",
    "write_text_atomic",
]
