"""COD's 3D branch against the detector trained alone, weight for weight.

COD's LiDAR queries are detached (``DESIGN.md``: the detections are the queries, detached), so
the image losses never reach the 3D branch. The only way calibration noise reaches it is the
crop of the points to the camera's view, which goes through the calibration a frame is given
(``calib_used``). So a COD trained without noise should hold the weights of the detector
trained alone bit for bit, and a 3D-AP gap between COD trained with noise and the detector
alone is that crop's doing, not joint training's. This table measures it in every run.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import torch

from cod_core.benchmark.plan import RunPlan
from cod_core.benchmark.tables import TableData

#: where a ConsistencyDetector keeps its 3D detector (``fusion/model.py``)
BRANCH_PREFIX = "detector3d."


def compare_branch(
    cod_model: Mapping[str, torch.Tensor], lidar_model: Mapping[str, torch.Tensor]
) -> dict[str, Any]:
    """Compare the 3D branch of a COD state dict with a bare detector's state dict.

    Returns:
        ``tensors`` (the detector's), ``equal`` (bit for bit), ``max_abs_difference`` over the
        floating-point tensors, and ``missing`` (detector keys the COD model lacks, or whose
        shape differs).
    """
    equal, worst, missing = 0, 0.0, []
    for key, tensor in lidar_model.items():
        other = cod_model.get(BRANCH_PREFIX + key)
        if other is None or other.shape != tensor.shape:
            missing.append(key)
            continue
        if torch.equal(other, tensor):
            equal += 1
        elif tensor.is_floating_point():
            worst = max(worst, float((other.double() - tensor.double()).abs().max()))
    return {
        "tensors": len(lidar_model),
        "equal": equal,
        "max_abs_difference": worst,
        "missing": missing,
    }


def _caption(rows: Mapping[str, dict[str, Any]], clean: str | None) -> str:
    lead = (
        "COD's LiDAR queries are detached, so the image losses never reach its 3D branch; "
        "calibration noise reaches it only through the crop of the points to the camera's view"
    )
    if clean is None:
        return lead + ". --ablation adds a COD trained without noise, whose branch should equal it."
    same = rows[clean]["equal"] == rows[clean]["tensors"] and not rows[clean]["missing"]
    if same:
        return (
            lead + ". COD trained without noise holds the detector-alone weights bit for bit, "
            "so a 3D gap of COD trained with noise to the detector alone is that crop's effect."
        )
    return (
        lead + ". Yet COD trained without noise differs from the detector alone: something "
        "else reaches the 3D branch."
    )


def branch_weight_table(
    plan: RunPlan, checkpoint: Callable[[str], Path]
) -> tuple[TableData, dict[str, dict[str, Any]]] | None:
    """The table of every COD training's 3D branch against the ``lidar`` training, and its
    numbers per training name; None when the run trains no detector alone."""
    from cod_core.engine.checkpoint import read_checkpoint

    names = {t.name for t in plan.trainings}
    if "lidar" not in names:
        return None
    lidar = read_checkpoint(checkpoint("lidar"))["model"]
    rows: dict[str, dict[str, Any]] = {}
    for training in plan.trainings:
        if training.kind != "cod":
            continue
        cod = read_checkpoint(checkpoint(training.name))["model"]
        rows[training.name] = {
            "training_noise": training.calibration_noise,
            **compare_branch(cod, lidar),
        }
    clean = next((n for n, r in rows.items() if r["training_noise"] == "none"), None)
    table = TableData(
        key="branch_weights",
        title="COD's 3D branch against the detector trained alone — weight tensors",
        columns=("COD model", "training noise", "tensors", "bit-equal", "max |difference|"),
        rows=tuple(
            (
                f"`{name}`",
                r["training_noise"],
                str(r["tensors"]),
                str(r["equal"]),
                f"{r['max_abs_difference']:.3g}",
            )
            for name, r in rows.items()
        ),
        caption=_caption(rows, clean),
    )
    return table, rows
