"""COD's 3D branch against the detector trained alone, weight for weight.

COD's LiDAR queries are detached (``DESIGN.md``: the detections are the queries, detached), so
the image losses never reach the 3D branch. The only way calibration noise reaches it is the
crop of the points to the camera's view, which by default goes through the frame's
``calib_used`` (the noisy calibration). So a COD trained without noise should hold the weights
of the detector trained alone bit for bit, and a 3D-AP gap between COD trained with noise and the
detector alone is that crop's doing, not joint training's. With ``--train-crop given`` the
training crops through the files' calibration instead, and every COD, with noise or without,
should hold them. This table measures it in every run that trains the detector alone.
"""

from __future__ import annotations

import math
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
        ``tensors`` (the detector's), ``equal`` (bit for bit; integer buffers that differ count
        as not equal), ``max_abs_difference`` over the floating-point tensors (NaN when either
        side holds a NaN there), and ``missing`` (detector keys the COD model lacks, or whose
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
        elif tensor.is_floating_point() and other.numel():
            gap = float((other.double() - tensor.double()).abs().max())
            worst = gap if math.isnan(gap) or math.isnan(worst) else max(worst, gap)
    return {
        "tensors": len(lidar_model),
        "equal": equal,
        "max_abs_difference": worst,
        "missing": missing,
    }


def branch_caption(
    rows: Mapping[str, Mapping[str, Any]], *, deterministic: bool, given_crop: bool = False
) -> str:
    """What the table shows. ``rows``: each COD training's :func:`compare_branch` and
    ``training_noise``; ``deterministic``: whether the trainings were bit-reproducible (one CPU
    process; CUDA kernels and several processes are not), without which equality is not
    expected and no conclusion is drawn; ``given_crop``: ``--train-crop given``, under which
    every row should be equal, not only those trained without noise."""
    lead = "COD's LiDAR queries are detached, so the image losses never reach its 3D branch" + (
        ", and its training crops the points through the files' calibration, so the calibration "
        "noise does not reach the branch either"
        if given_crop
        else "; calibration noise reaches it only through the crop of the points to the "
        "camera's view"
    )
    if not deterministic:
        return lead + (
            ". These trainings ran on a GPU or in several processes, whose kernels are not "
            "bit-reproducible: the weights are not expected to be equal, compare the differences."
        )
    expected = {n: r for n, r in rows.items() if given_crop or r["training_noise"] == "none"}
    if not expected:
        return lead + ". --ablation adds a COD trained without noise, whose branch should equal it."
    differ = [n for n, r in expected.items() if r["equal"] != r["tensors"] or r["missing"]]
    if not differ:
        if given_crop:
            return lead + (
                ". Every COD training here holds the detector-alone weights bit for bit: COD's 3D "
                "boxes are the detector alone's, and its 3D AP differs only through fused scores."
            )
        return (
            lead + ". COD trained without noise holds the detector-alone weights bit for bit, "
            "so a 3D gap of COD trained with noise to the detector alone is that crop's effect."
        )
    missing = sum(len(expected[n]["missing"]) for n in differ)
    reshaped = f" ({missing} tensors missing or reshaped)" if missing else ""
    names = ", ".join(f"`{n}`" for n in differ)
    verb = "differ" if len(differ) > 1 else "differs"
    return (
        lead + f". Yet {names} {verb} from the detector alone{reshaped}: "
        "something else reaches the 3D branch."
    )


def branch_weight_table(
    plan: RunPlan, checkpoint: Callable[[str], Path], *, deterministic: bool
) -> TableData | None:
    """The table of every COD training's 3D branch against the ``lidar`` training, with the
    weights each is predicted with (:func:`~cod_core.engine.checkpoint.evaluated_weights`);
    None when the run trains no detector alone or a checkpoint cannot be read (it is an
    addition to the report, never a reason for the report to fail)."""
    from cod_core.engine.checkpoint import CheckpointError, evaluated_weights, read_checkpoint

    if "lidar" not in {t.name for t in plan.trainings}:
        return None
    try:
        lidar = evaluated_weights(read_checkpoint(checkpoint("lidar")))
        rows: dict[str, dict[str, Any]] = {}
        for training in plan.trainings:
            if training.kind == "cod":
                cod = evaluated_weights(read_checkpoint(checkpoint(training.name)))
                rows[training.name] = {
                    "training_noise": training.calibration_noise,
                    **compare_branch(cod, lidar),
                }
    except (CheckpointError, KeyError):
        return None
    return TableData(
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
        caption=branch_caption(
            rows, deterministic=deterministic, given_crop=plan.settings.train_crop == "given"
        ),
    )
