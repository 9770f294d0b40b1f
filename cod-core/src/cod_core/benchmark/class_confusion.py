"""Which class the detection of each ground-truth object carries (``class_confusion`` of
``eval/<prediction>.json``; the report's table: ``tables.confusion_table``).

AP and CP match a detection to an object only within one class, so a cyclist found in the right
place but labelled ``Pedestrian`` counts as a miss of the Cyclist class and a false positive of
the Pedestrian class, and a table of zeros cannot tell that from a cyclist nobody found. This
table tells them apart: each ground-truth object of the benchmark's classes (every difficulty,
as the CP counts) takes the detection of *any* class with the largest 3D IoU with it (KITTI
camera boxes), and is counted under that detection's class when the IoU is at least ``iou_3d``
(0.25 by default: the loose Pedestrian / Cyclist overlap), else under ``missed``. One detection
may be the best of two objects; the table counts objects, not a one-to-one matching.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from cod_core.benchmark.plan import CLASS_NAMES
from cod_eval.iou import iou_3d_paired
from cod_eval.kitti_objects import KittiObjects
from cod_eval.object_table import ObjectTable, within_frame_pairs

MISSED = "missed"
OTHER = "other"  # a best detection of a class outside CLASS_NAMES (Van, Truck, ...)
DEFAULT_IOU_3D = 0.25

__all__ = ["DEFAULT_IOU_3D", "MISSED", "OTHER", "class_confusion"]


def class_confusion(
    gt: Sequence[KittiObjects],
    dt: Sequence[KittiObjects],
    *,
    classes: Sequence[str] = CLASS_NAMES,
    iou_3d: float = DEFAULT_IOU_3D,
) -> dict[str, Any]:
    """Per ground-truth class, how many of its objects are best matched by a detection of each
    class (or missed).

    Args:
        gt / dt: ground-truth and result frames, the same frames in the same order.
        classes: the ground-truth classes counted (and the detection classes named).
        iou_3d: least 3D IoU of a best detection that counts.

    Returns:
        ``{"iou_3d": iou_3d, "counts": {gt class: {detected class | "other" | "missed": n,
        "objects": n}}}``.
    """
    if len(gt) != len(dt):
        raise ValueError(f"{len(gt)} ground-truth frames but {len(dt)} result frames")
    if not 0.0 < iou_3d <= 1.0:
        raise ValueError(f"iou_3d must lie in (0, 1], got {iou_3d}")
    gt_table, dt_table = ObjectTable.from_frames(gt), ObjectTable.from_frames(dt)
    lowered = {c.lower(): c for c in classes}
    keep = np.flatnonzero(np.isin(gt_table.names, list(lowered)))
    ia, ib = within_frame_pairs(gt_table.frame[keep], dt_table.frame, gt_table.n_frames)
    gi, di = keep[ia], ib
    iou = iou_3d_paired(gt_table.boxes3d[gi], dt_table.boxes3d[di]) if gi.size else np.zeros(0)
    best = np.full(len(gt_table), -1.0)
    best_dt = np.full(len(gt_table), -1, dtype=np.int64)
    order = np.lexsort((-iou, gi))  # per object, its largest IoU first
    first = np.ones(order.size, dtype=bool)
    first[1:] = gi[order][1:] != gi[order][:-1]
    chosen = order[first]
    best[gi[chosen]], best_dt[gi[chosen]] = iou[chosen], di[chosen]
    counts: dict[str, dict[str, int]] = {}
    for low, name in lowered.items():
        row = {c: 0 for c in classes} | {OTHER: 0, MISSED: 0}
        objects = np.flatnonzero(gt_table.names == low)
        for index in objects:
            if best[index] < iou_3d or best[index] <= 0.0:
                row[MISSED] += 1
            else:
                row[lowered.get(str(dt_table.names[best_dt[index]]), OTHER)] += 1
        row["objects"] = int(objects.size)
        counts[name] = row
    return {"iou_3d": float(iou_3d), "counts": counts}
