"""Which class the detection of each ground-truth object carries: the class confusion.

AP and CP match a detection to an object only within one class, so a cyclist found in the right
place but labelled ``Pedestrian`` counts as a miss of the Cyclist class and a false positive of
the Pedestrian class, and a table of zeros cannot tell that from a cyclist nobody found. The
class confusion tells them apart. Each ground-truth object of ``classes`` (every difficulty, as
CP counts objects) is counted

- under its own class when a detection of its class overlaps it with 3D IoU >= ``iou_3d``
  (KITTI camera boxes; 0.25 by default, the loose Pedestrian / Cyclist overlap);
- else under the class of the detection of any other class with the largest 3D IoU >=
  ``iou_3d`` (``other`` for a class outside ``classes``: Van, Truck, ...);
- else under ``missed``.

Scores are not read (every result line counts), and one detection may serve two objects: the
counts are of objects, not a one-to-one matching.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from cod_eval.iou import iou_3d_paired
from cod_eval.kitti_classes import DEFAULT_CLASSES
from cod_eval.kitti_objects import KittiObjects
from cod_eval.object_table import ObjectTable, check_same_frames, within_frame_pairs

MISSED = "missed"
OTHER = "other"
DEFAULT_CONFUSION_IOU_3D = 0.25

__all__ = ["DEFAULT_CONFUSION_IOU_3D", "MISSED", "OTHER", "class_confusion"]


def class_confusion(
    gt: Sequence[KittiObjects],
    dt: Sequence[KittiObjects],
    *,
    classes: Sequence[str] = DEFAULT_CLASSES,
    iou_3d: float = DEFAULT_CONFUSION_IOU_3D,
) -> dict[str, Any]:
    """Per ground-truth class, how many of its objects are found under their own class, under
    another class, or missed (see the module docstring).

    Args:
        gt / dt: ground-truth and result frames, the same frames in the same order.
        classes: the ground-truth classes counted (and the detection classes named).
        iou_3d: least 3D IoU of a detection that counts, in (0, 1].

    Returns:
        ``{"iou_3d": iou_3d, "counts": {gt class: {class | "other" | "missed": n,
        "objects": n}}}``, the classes spelled as given.
    """
    check_same_frames(gt, dt)
    if not 0.0 < iou_3d <= 1.0:
        raise ValueError(f"iou_3d must lie in (0, 1], got {iou_3d}")
    gt_table, dt_table = ObjectTable.from_frames(gt), ObjectTable.from_frames(dt)
    lowered = {c.lower(): c for c in classes}
    keep = np.flatnonzero(np.isin(gt_table.names, list(lowered)))
    ia, ib = within_frame_pairs(gt_table.frame[keep], dt_table.frame, gt_table.n_frames)
    gi, di = keep[ia], ib
    iou = iou_3d_paired(gt_table.boxes3d[gi], dt_table.boxes3d[di]) if gi.size else np.zeros(0)
    counted = iou >= iou_3d
    gi, di, iou = gi[counted], di[counted], iou[counted]
    own = gt_table.names[gi] == dt_table.names[di]
    found_as_own = np.zeros(len(gt_table), dtype=bool)
    found_as_own[gi[own]] = True
    # per object without an own-class detection, the other-class detection of largest IoU
    gi, di, iou = gi[~own], di[~own], iou[~own]
    order = np.lexsort((-iou, gi))  # by object, then by IoU, largest first
    first = np.ones(order.size, dtype=bool)
    first[1:] = gi[order][1:] != gi[order][:-1]
    best_other = np.full(len(gt_table), -1, dtype=np.int64)
    best_other[gi[order[first]]] = di[order[first]]
    counts: dict[str, dict[str, int]] = {}
    for low, name in lowered.items():
        row = {c: 0 for c in classes} | {OTHER: 0, MISSED: 0}
        objects = np.flatnonzero(gt_table.names == low)
        for index in objects:
            if found_as_own[index]:
                row[name] += 1
            elif best_other[index] >= 0:
                row[lowered.get(str(dt_table.names[best_other[index]]), OTHER)] += 1
            else:
                row[MISSED] += 1
        row["objects"] = int(objects.size)
        counts[name] = row
    return {"iou_3d": float(iou_3d), "counts": counts}
