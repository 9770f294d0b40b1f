"""Hand-made score dicts shaped as ``PredictionScores.to_dict()``, for the rules of the claims.

Only the numbers the claims read are set: Car moderate Bbox AP at the strict overlaps and 3D AP
at the loose ones, and CP per class. The other overlap's Car number is -1, so a rule that reads
the wrong overlap shows it.
"""

from __future__ import annotations

from cod_core.benchmark.plan import CLASS_NAMES, NOISE_SETTINGS


def prediction(bbox_car: float, ap3d_car: float, cp: float) -> dict:
    """One prediction's scores: Car moderate Bbox (strict) and 3D (loose), CP of every class."""

    def kitti(bbox, ap3d):
        per_class = {
            c: {"bbox": {"R40": [0.0, bbox if c == "Car" else 0.0, 0.0]},
                "3d": {"R40": [0.0, ap3d if c == "Car" else 0.0, 0.0]}}
            for c in CLASS_NAMES
        }  # fmt: skip
        return {"kitti": per_class, "mAP": {}}

    return {
        "kitti_strict": kitti(bbox_car, -1.0),
        "kitti_loose": kitti(-1.0, ap3d_car),
        "cp": {"cp": {c: {"cp": cp} for c in CLASS_NAMES}},
    }


def run_scores(**by_prediction: dict) -> dict:
    """A run's scores: every method x noise setting at zero, except ``by_prediction``."""
    scores = {
        f"{m}-{n}": prediction(0.0, 0.0, 0.0)
        for m in ("cod", "projection", "matching")
        for n in NOISE_SETTINGS
    }
    scores.update(by_prediction)
    return scores


def printed(plan, verdicts) -> str:
    """What ``print_results`` shows in the terminal for ``verdicts`` (no tables)."""
    from rich.console import Console

    from cod_core.benchmark.report import print_results

    console = Console(record=True, width=600)
    print_results(console, plan, [], verdicts)
    return console.export_text()
