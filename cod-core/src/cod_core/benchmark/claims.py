"""The claims the benchmark tests and the floors of the default run, each judged PASS or FAIL.

Every verdict is computed from the measured numbers of the held-out validation split; nothing
here is tuned. All AP numbers are R40 in percent; Bbox AP uses IoU 0.7 for Car, the 3D AP of the
floors and of the joint-training claim IoU 0.5 (KITTI's loose Car overlap).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any

from cod_core.benchmark.plan import CLASS_NAMES, RunPlan
from cod_core.benchmark.scoring import ap_value, cp_value

#: the rules' numbers (percent points or ratios), read also by the seed summary's margin rows
NOISY_BBOX_RATIO = 1.5  # under paper noise, COD's Car Bbox AP >= this x projection's
CLEAN_BBOX_ALLOWANCE = 10.0  # noise-free, COD's Car Bbox AP >= projection's - this
JOINT_3D_ALLOWANCE = 3.0  # COD's Car 3D AP >= the detector alone's - this
FLOOR_BBOX = 60.0  # COD's noise-free Car Bbox AP
FLOOR_3D = 70.0  # COD's Car 3D AP (IoU 0.5)
DAIR_COLLAPSE_RATIO = 2.0  # on DAIR-V2X-I, COD's Car Bbox AP >= this x projection's


@dataclass(frozen=True, kw_only=True)
class Verdict:
    """One claim or floor: what it says, the rule, the measured numbers and PASS/FAIL."""

    key: str
    kind: str  # claim | floor
    statement: str
    numbers: str
    passed: bool

    @property
    def label(self) -> str:
        return "PASS" if self.passed else "FAIL"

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
        )


def car_bbox_ap(scores: Mapping[str, Any]) -> float:
    """Car moderate Bbox AP R40 at IoU 0.7 (0.0 where not evaluated), as every rule reads it."""
    return ap_value(scores, "Car", "bbox") or 0.0


def car_3d_ap(scores: Mapping[str, Any]) -> float:
    """Car moderate 3D AP R40 at IoU 0.5 (0.0 where not evaluated), as every rule reads it."""
    return ap_value(scores, "Car", "3d", overlaps="loose") or 0.0


def _cp_numbers(
    cod: Mapping[str, float],
    matching: Mapping[str, float],
    scores: Mapping[str, Mapping[str, Any]],
) -> str:
    """``Car 74.1 vs 57.1, ...``; a class neither method finds once is marked untested, since
    ``0 >= 0`` holds without telling anything about consistency, and where the detector alone
    puts those objects under another class (its class confusion), that is said too."""
    return ", ".join(
        f"{c} {cod[c]:.1f} vs {matching[c]:.1f}"
        + (f" (untested: {_untested(c, scores)})" if cod[c] == 0 and matching[c] == 0 else "")
        for c in CLASS_NAMES
    )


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
            passed=cod_noisy >= NOISY_BBOX_RATIO * proj_noisy and cod_noisy > 0,
        )
    )
    cp_cod = {c: cp_value(scores["cod-paper"], c) for c in CLASS_NAMES}
    cp_match = {c: cp_value(scores["matching-paper"], c) for c in CLASS_NAMES}
    out.append(
        Verdict(
            key="noisy_cp",
            kind="claim",
            statement="under paper noise, COD's CP >= matching's CP for each class",
            numbers=_cp_numbers(cp_cod, cp_match, scores),
            passed=all(cp_cod[c] >= cp_match[c] for c in CLASS_NAMES),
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
    cp_cod = {c: cp_value(scores["cod-none"], c) for c in CLASS_NAMES}
    cp_match = {c: cp_value(scores["matching-none"], c) for c in CLASS_NAMES}
    return [
        Verdict(
            key="dair_projection_collapse",
            kind="claim",
            statement="on DAIR-V2X-I (calibration with a fixed error), COD's Bbox AP "
            "(Car, moderate, IoU 0.7) >= 2x projection's",
            numbers=f"COD {cod:.1f} vs projection {proj:.1f}{_ceiling_note(ceilings)}",
            passed=cod >= DAIR_COLLAPSE_RATIO * proj and cod > 0,
        ),
        Verdict(
            key="dair_cp",
            kind="claim",
            statement="on DAIR-V2X-I, COD's CP >= matching's CP for each class",
            numbers=_cp_numbers(cp_cod, cp_match, scores),
            passed=all(cp_cod[c] >= cp_match[c] for c in CLASS_NAMES),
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
