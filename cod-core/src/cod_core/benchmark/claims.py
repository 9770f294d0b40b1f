"""The claims the benchmark tests and the floors of the default run, each judged PASS or FAIL.

Every verdict is computed from the measured numbers of the held-out validation split; nothing
here is tuned. A claim whose compared numbers are all 0 (nothing detected, or no ground truth of
the class) is UNTESTED, not PASS: ``0 >= 1.5 x 0`` or ``0 >= 0 - 10`` hold without telling
anything about the methods; the verdict says why in words. A floor compares one number with a
fixed value and is always PASS or FAIL. All AP numbers are R40 in percent; Bbox AP uses IoU 0.7 for Car, the 3D AP of the
floors and of the joint-training claim IoU 0.5 (KITTI's loose Car overlap).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any

from cod_core.benchmark.plan import CLASS_NAMES, RunPlan
from cod_core.benchmark.scoring import DIFFICULTY_INDEX, ap_value, cp_value

#: the rules' numbers (percent points or ratios), read also by the seed summary's margin rows
NOISY_BBOX_RATIO = 1.5  # under paper noise, COD's Car Bbox AP >= this x projection's
CLEAN_BBOX_ALLOWANCE = 10.0  # noise-free, COD's Car Bbox AP >= projection's - this
JOINT_3D_ALLOWANCE = 3.0  # COD's Car 3D AP >= the detector alone's - this
FLOOR_BBOX = 60.0  # COD's noise-free Car Bbox AP
FLOOR_3D = 70.0  # COD's Car 3D AP (IoU 0.5)
DAIR_COLLAPSE_RATIO = 2.0  # on DAIR-V2X-I, COD's Car Bbox AP >= this x projection's


@dataclass(frozen=True, kw_only=True)
class Verdict:
    """One claim or floor: what it says, the rule, the measured numbers and PASS/FAIL;
    ``untested``: why the numbers cannot test the claim (then the label is UNTESTED and
    ``passed`` False: not a PASS, not a FAIL)."""

    key: str
    kind: str  # claim | floor
    statement: str
    numbers: str
    passed: bool
    untested: str | None = None

    def __post_init__(self) -> None:
        if self.untested:  # a rule that holds on numbers that test nothing is no PASS
            object.__setattr__(self, "passed", False)

    @property
    def label(self) -> str:
        if self.untested:
            return "UNTESTED"
        return "PASS" if self.passed else "FAIL"

    @property
    def failed(self) -> bool:
        """Tested and did not hold."""
        return not self.passed and not self.untested

    @property
    def shown_numbers(self) -> str:
        """The numbers and, for an untested claim, why it is untested."""
        return self.numbers + (f" (UNTESTED: {self.untested})" if self.untested else "")

    def to_dict(self) -> dict[str, Any]:
        return {**asdict(self), "verdict": self.label}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Verdict:
        """The inverse of :meth:`to_dict`."""
        return cls(
            key=data["key"],
            kind=data["kind"],
            statement=data["statement"],
            numbers=data["numbers"],
            passed=bool(data["passed"]),
            untested=data.get("untested"),
        )


def car_bbox_ap(scores: Mapping[str, Any]) -> float:
    """Car moderate Bbox AP R40 at IoU 0.7 (0.0 where not evaluated), as every rule reads it."""
    return ap_value(scores, "Car", "bbox") or 0.0


def car_3d_ap(scores: Mapping[str, Any]) -> float:
    """Car moderate 3D AP R40 at IoU 0.5 (0.0 where not evaluated), as every rule reads it."""
    return ap_value(scores, "Car", "3d", overlaps="loose") or 0.0


def ground_truth_count(scores: Mapping[str, Any], class_name: str) -> float | None:
    """The ground-truth objects of one class cod-eval's CP counted (a mean over seeds for
    ``--seeds N``); None where the scores do not say."""
    entry = scores.get("cp", {}).get("cp", {}).get(class_name, {})
    gt = entry.get("gt")
    return None if gt is None else float(gt)


def has_ground_truth(scores: Mapping[str, Any], class_name: str) -> bool:
    """False only where cod-eval counted no ground-truth object of the class: its AP and CP
    are then undefined (cod-eval writes 0), shown as n/a and left out of the means."""
    return ground_truth_count(scores, class_name) != 0


def has_ground_truth_at(scores: Mapping[str, Any], class_name: str, difficulty: str) -> bool:
    """False where cod-eval counted no ground-truth object of the class at ``difficulty`` (its
    AP there is 0 by definition); True where the scores do not count them (older runs)."""
    counts = scores.get("kitti_strict", {}).get("settings", {}).get("ground_truth", {})
    per_difficulty = counts.get(class_name)
    return per_difficulty is None or per_difficulty[DIFFICULTY_INDEX[difficulty]] != 0


def _no_truth(class_name: str) -> str:
    return f"no ground-truth {class_name} objects in the validation frames"


def _cp_numbers(
    cod: Mapping[str, float],
    matching: Mapping[str, float],
    scores: Mapping[str, Mapping[str, Any]],
    untested: Mapping[str, str],
) -> str:
    """``Car 74.1 vs 57.1, ...``; a class without ground truth is n/a, a class neither method
    finds once is marked untested, since ``0 >= 0`` holds without telling anything about
    consistency, and where the detector alone puts those objects under another class (its
    class confusion), that is said too. Both are left out of the verdict."""
    parts = []
    for c in CLASS_NAMES:
        if c in untested and untested[c].startswith("no ground-truth"):
            parts.append(f"{c} n/a vs n/a (untested: {untested[c]})")
        else:
            parts.append(
                f"{c} {cod[c]:.1f} vs {matching[c]:.1f}"
                + (f" (untested: {untested[c]})" if c in untested else "")
            )
    return ", ".join(parts)


def _untested_classes(
    cod: Mapping[str, float],
    matching: Mapping[str, float],
    cod_scores: Mapping[str, Any],
    scores: Mapping[str, Mapping[str, Any]],
) -> dict[str, str]:
    """The classes the CP claim cannot test, with why: no ground truth, or 0 vs 0."""
    out = {}
    for c in CLASS_NAMES:
        if not has_ground_truth(cod_scores, c):
            out[c] = _no_truth(c)
        elif cod[c] == 0 and matching[c] == 0:
            out[c] = _untested(c, scores)
    return out


def _cp_verdict(
    key: str,
    statement: str,
    cod_name: str,
    matching_name: str,
    scores: Mapping[str, Mapping[str, Any]],
) -> Verdict:
    """COD's CP >= matching's for each class the numbers test; UNTESTED when none does."""
    cod = {c: cp_value(scores[cod_name], c) for c in CLASS_NAMES}
    matching = {c: cp_value(scores[matching_name], c) for c in CLASS_NAMES}
    untested = _untested_classes(cod, matching, scores[cod_name], scores)
    tested = [c for c in CLASS_NAMES if c not in untested]
    return Verdict(
        key=key,
        kind="claim",
        statement=statement,
        numbers=_cp_numbers(cod, matching, scores, untested),
        passed=bool(tested) and all(cod[c] >= matching[c] for c in tested),
        untested=None if tested else "every class is untested",
    )


def _both_zero(
    cod: float, other: float, scores: Mapping[str, Any], what: str, other_name: str
) -> str | None:
    """Why a Car rule comparing ``cod`` and ``other`` tests nothing, or None: both 0."""
    if cod != 0 or other != 0:
        return None
    if not has_ground_truth(scores, "Car"):
        return _no_truth("Car")
    if not has_ground_truth_at(scores, "Car", "moderate"):
        return "no ground-truth Car objects at moderate difficulty in the validation frames"
    return f"nothing detected: COD and {other_name} both have {what} 0.0, which tells nothing"


def _untested(class_name: str, scores: Mapping[str, Mapping[str, Any]]) -> str:
    """Why a class has no consistent detection: none found, or found under another class."""
    confusion = scores.get("projection-none", {}).get("class_confusion")
    if not confusion:
        return "neither method finds one"
    row = confusion["counts"][class_name]
    other = max((c for c in CLASS_NAMES if c != class_name), key=lambda c: row[c])
    found, objects = round(row[other], 1), round(row["objects"], 1)  # means over seeds
    if found <= 0:
        return "neither method finds one"
    return (
        f"neither method finds one; the detector alone finds {found:g} of the {objects:g}"
        f" objects but labels them {other} (class confusion table)"
    )


def kitti_verdicts(scores: Mapping[str, Mapping[str, Any]]) -> list[Verdict]:
    """The four claims and two floors of the synthetic KITTI-format benchmark."""
    out = []
    cod_noisy, proj_noisy = (
        car_bbox_ap(scores["cod-paper"]),
        car_bbox_ap(scores["projection-paper"]),
    )
    out.append(
        Verdict(
            key="noisy_bbox_ratio",
            kind="claim",
            statement="under paper noise, COD's Bbox AP (Car, moderate, IoU 0.7) >= 1.5x projection's",
            numbers=f"COD {cod_noisy:.1f} vs projection {proj_noisy:.1f} "
            f"(x{cod_noisy / proj_noisy:.2f})"
            if proj_noisy > 0
            else f"COD {cod_noisy:.1f} vs projection {proj_noisy:.1f}",
            passed=cod_noisy >= NOISY_BBOX_RATIO * proj_noisy,
            untested=_both_zero(
                cod_noisy, proj_noisy, scores["cod-paper"], "Car Bbox AP", "projection"
            ),
        )
    )
    out.append(
        _cp_verdict(
            "noisy_cp",
            "under paper noise, COD's CP >= matching's CP for each class it tests",
            "cod-paper",
            "matching-paper",
            scores,
        )
    )
    cod_clean, proj_clean = car_bbox_ap(scores["cod-none"]), car_bbox_ap(scores["projection-none"])
    out.append(
        Verdict(
            key="clean_bbox_gap",
            kind="claim",
            statement="noise-free, COD's Bbox AP (Car, moderate, IoU 0.7) within 10 points of projection's",
            numbers=f"COD {cod_clean:.1f} vs projection {proj_clean:.1f} ({cod_clean - proj_clean:+.1f})",
            passed=cod_clean >= proj_clean - CLEAN_BBOX_ALLOWANCE,
            untested=_both_zero(
                cod_clean, proj_clean, scores["cod-none"], "Car Bbox AP", "projection"
            ),
        )
    )
    cod3d, alone3d = car_3d_ap(scores["cod-none"]), car_3d_ap(scores["projection-none"])
    branch = (
        f"; COD's 3D branch alone (raw detections, its own scores) {car_3d_ap(scores['cod3d-none']):.1f}"
        if "cod3d-none" in scores
        else ""
    )
    out.append(
        Verdict(
            key="joint_3d_gap",
            kind="claim",
            statement="COD's 3D AP (Car, moderate, IoU 0.5) within 3 points of the detector trained alone",
            numbers=f"COD {cod3d:.1f} vs alone {alone3d:.1f} ({cod3d - alone3d:+.1f}){branch}",
            passed=cod3d >= alone3d - JOINT_3D_ALLOWANCE,
            untested=_both_zero(
                cod3d, alone3d, scores["cod-none"], "Car 3D AP", "the detector alone"
            ),
        )
    )
    out.append(
        Verdict(
            key="floor_bbox",
            kind="floor",
            statement="COD's noise-free Bbox AP (Car, moderate, IoU 0.7) >= 60",
            numbers=f"{cod_clean:.1f}",
            passed=cod_clean >= FLOOR_BBOX,
        )
    )
    out.append(
        Verdict(
            key="floor_3d",
            kind="floor",
            statement="COD's 3D AP (Car, moderate, IoU 0.5) >= 70",
            numbers=f"{cod3d:.1f}",
            passed=cod3d >= FLOOR_3D,
        )
    )
    return out


def _ceiling_note(ceilings: Mapping[str, Any] | None) -> str:
    """The projection ceiling of Car under the written calibration, for the collapse claim."""
    car = ((ceilings or {}).get("none") or {}).get("Car") or {}
    if car.get("share") is None:
        return ""
    return (
        f"; ceiling: {car['share']:.1f}% of moderate cars' ground-truth boxes project to IoU >= "
        f"0.7 through the written calibration (mean IoU {car['mean_iou']:.2f})"
    )


def dair_verdicts(
    scores: Mapping[str, Mapping[str, Any]], *, ceilings: Mapping[str, Any] | None = None
) -> list[Verdict]:
    """Synthetic DAIR-V2X-I: the written calibration carries a fixed extrinsic error, so the
    projection baseline collapses while COD, which regresses 2D boxes from the image, does not.
    "Collapses while COD's does not" is judged as: COD's Bbox AP >= 2x projection's. The
    projection ceiling (ground truth projected, when measured) is printed beside it: it tells
    whether the data's calibration error alone can collapse projection."""
    cod, proj = car_bbox_ap(scores["cod-none"]), car_bbox_ap(scores["projection-none"])
    return [
        Verdict(
            key="dair_projection_collapse",
            kind="claim",
            statement="on DAIR-V2X-I (calibration with a fixed error), COD's Bbox AP "
            "(Car, moderate, IoU 0.7) >= 2x projection's",
            numbers=f"COD {cod:.1f} vs projection {proj:.1f}{_ceiling_note(ceilings)}",
            passed=cod >= DAIR_COLLAPSE_RATIO * proj,
            untested=_both_zero(cod, proj, scores["cod-none"], "Car Bbox AP", "projection"),
        ),
        _cp_verdict(
            "dair_cp",
            "on DAIR-V2X-I, COD's CP >= matching's CP for each class it tests",
            "cod-none",
            "matching-none",
            scores,
        ),
    ]


def run_verdicts(
    plan: RunPlan,
    scores: Mapping[str, Mapping[str, Any]],
    *,
    ceilings: Mapping[str, Any] | None = None,
) -> list[Verdict]:
    """The verdicts that apply to the run's dataset."""
    if plan.settings.dataset == "dair-v2x-i":
        return dair_verdicts(scores, ceilings=ceilings)
    return kitti_verdicts(scores)
