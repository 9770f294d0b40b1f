"""The numbers a report table shows, and ``n/a`` where cod-eval's number means nothing.

cod-eval writes AP 0 and CP 0 for a class without ground truth, as the devkit does (and its
mAP counts that 0). A table shows such a cell as ``n/a`` and leaves it out of its means:

- a class without any ground-truth object in the validation frames (CP's count, all of them);
- a class with objects but none at one difficulty (KITTI's difficulties nest, so that is easy
  or easy and moderate: objects too small, occluded or truncated for them), read from
  cod-eval's ``settings.ground_truth`` counts. Scores written before cod-eval counted them
  show such a cell as cod-eval's 0, as before.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from cod_core.benchmark.claims import has_ground_truth, has_ground_truth_at
from cod_core.benchmark.plan import CLASS_NAMES
from cod_core.benchmark.scoring import ap_value, cp_value

__all__ = [
    "class_ap",
    "class_cp",
    "empty_difficulties",
    "fmt",
    "no_truth_note",
    "without_ground_truth",
]


def fmt(value: float | None) -> str:
    """A percentage with one decimal, or ``n/a`` when not evaluated."""
    return "n/a" if value is None else f"{value:.1f}"


def without_ground_truth(scores: Sequence[Mapping[str, Any]]) -> list[str]:
    """The classes cod-eval counted no ground-truth object of, in any of ``scores``."""
    return [c for c in CLASS_NAMES if any(not has_ground_truth(s, c) for s in scores)]


def _counted(scores: Mapping[str, Any], class_name: str, difficulty: str) -> bool:
    return has_ground_truth(scores, class_name) and has_ground_truth_at(
        scores, class_name, difficulty
    )


def empty_difficulties(
    scores: Sequence[Mapping[str, Any]], difficulties: Sequence[str]
) -> list[str]:
    """``Cyclist easy``, ...: the classes (that have ground truth) and difficulties where some of
    ``scores`` counted no ground-truth object."""
    missing = set(without_ground_truth(scores))
    return [
        f"{c} {d}"
        for c in CLASS_NAMES
        if c not in missing
        for d in difficulties
        if any(not has_ground_truth_at(s, c, d) for s in scores)
    ]


def no_truth_note(
    classes: Sequence[str], mean: str | None = "mAP", *, cells: Sequence[str] = ()
) -> str:
    """The caption's words for :func:`without_ground_truth` and :func:`empty_difficulties`
    (empty when there are none); ``mean``: the column they are left out of."""
    left_out = f", left out of the {mean}" if mean else ""
    note = ""
    if classes:
        note += (
            f"; n/a: no ground-truth {' / '.join(classes)} objects in the validation frames (AP "
            f"and CP undefined, cod-eval writes 0){left_out}"
        )
    if cells:
        note += (
            f"; n/a: no ground-truth objects at {', '.join(cells)} (AP undefined, cod-eval "
            f"writes 0){left_out}"
        )
    return note


def class_ap(
    scores: Mapping[str, Any],
    group: str,
    metric: str,
    difficulty: str = "moderate",
    *,
    overlaps: str = "strict",
) -> float | None:
    """:func:`ap_value`, None (n/a) for a class without ground truth (at ``difficulty``);
    ``"mAP"`` is then the mean over the classes with ground truth there (cod-eval's own mAP
    counts the others as 0)."""
    if group != "mAP":
        if not _counted(scores, group, difficulty):
            return None
        return ap_value(scores, group, metric, difficulty, overlaps=overlaps)
    kept = [c for c in CLASS_NAMES if _counted(scores, c, difficulty)]
    if len(kept) == len(CLASS_NAMES):
        return ap_value(scores, "mAP", metric, difficulty, overlaps=overlaps)
    values = [ap_value(scores, c, metric, difficulty, overlaps=overlaps) for c in kept]
    values = [v for v in values if v is not None]
    return sum(values) / len(values) if values else None


def class_cp(scores: Mapping[str, Any], class_name: str) -> float | None:
    """CP of one class, None (n/a) where the class has no ground truth."""
    return cp_value(scores, class_name) if has_ground_truth(scores, class_name) else None
