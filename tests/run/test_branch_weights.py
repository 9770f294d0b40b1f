"""COD's 3D branch against the detector trained alone: the comparison itself, and the design
property it measures — a COD trained without calibration noise holds the detector-alone
weights bit for bit (its queries are detached; noise reaches the branch only through the
points' crop to the camera's view)."""

from __future__ import annotations

import json
import math

import torch

from cod_core.benchmark.branch_weights import BRANCH_PREFIX, branch_caption, compare_branch


def _detector_state() -> dict[str, torch.Tensor]:
    generator = torch.Generator().manual_seed(0)
    return {
        "conv.weight": torch.randn(4, 3, generator=generator),
        "bn.running_mean": torch.randn(4, generator=generator),
        "bn.num_batches_tracked": torch.tensor(7),
    }


def test_equal_changed_and_missing_tensors_are_told_apart():
    lidar = _detector_state()
    cod = {BRANCH_PREFIX + k: v.clone() for k, v in lidar.items()}
    cod["image.head.weight"] = torch.ones(2)  # the image branch is not compared
    assert compare_branch(cod, lidar) == {
        "tensors": 3, "equal": 3, "max_abs_difference": 0.0, "missing": [],
    }  # fmt: skip
    cod[BRANCH_PREFIX + "conv.weight"] = lidar["conv.weight"] + 0.25
    del cod[BRANCH_PREFIX + "bn.running_mean"]
    found = compare_branch(cod, lidar)
    assert found["equal"] == 1 and found["missing"] == ["bn.running_mean"]
    assert abs(found["max_abs_difference"] - 0.25) < 1e-6


def test_cod_trained_without_noise_holds_the_detector_alone_weights(micro_run, tmp_path):
    out = tmp_path / "run"
    result = micro_run("--detector", "pointpillars", "--ablation", "--out", str(out))
    assert result.exit_code == 0, result.output
    table = json.loads((out / "report.json").read_text())["tables"]["branch_weights"]
    rows = {row[0]: row for row in table["rows"]}
    assert set(rows) == {"`cod`", "`cod_clean`"}
    _name, noise, tensors, equal, difference = rows["`cod_clean`"]
    assert noise == "none" and int(tensors) > 50
    assert equal == tensors and float(difference) == 0.0
    assert "holds the detector-alone weights bit for bit" in table["caption"]
    # the comparison tells them apart: with noise the crop moves and the branch trains otherwise
    assert rows["`cod`"][1] == "paper" and rows["`cod`"][2] == tensors
    assert int(rows["`cod`"][3]) < int(tensors) and float(rows["`cod`"][4]) > 0.0


def test_the_caption_concludes_only_from_a_reproducible_training():
    same = {"training_noise": "none", "tensors": 3, "equal": 3, "missing": []}
    other = {"training_noise": "none", "tensors": 3, "equal": 2, "missing": ["bn.running_mean"]}
    assert "bit for bit" in branch_caption({"c": same}, deterministic=True)
    assert "something else reaches" in branch_caption({"c": other}, deterministic=True)
    assert "1 tensors missing" in branch_caption({"c": other}, deterministic=True)
    on_gpu = branch_caption({"c": other}, deterministic=False)
    assert "not expected to be equal" in on_gpu and "something else" not in on_gpu
    noisy = {**same, "training_noise": "paper", "equal": 1}
    assert "--ablation adds" in branch_caption({"n": noisy}, deterministic=True)
    # the default crop expects only the noise-free COD equal; the given crop every COD
    assert "that crop's effect" in branch_caption({"n": noisy, "c": same}, deterministic=True)
    given = branch_caption({"n": noisy, "c": same}, deterministic=True, given_crop=True)
    assert "Yet `n` differ" in given and "files' calibration" in given
    both = branch_caption({"n": {**noisy, "equal": 3}, "c": same}, deterministic=True,
                          given_crop=True)  # fmt: skip
    assert "Every COD training here holds the detector-alone weights bit for bit" in both


def test_with_the_given_crop_every_cod_holds_the_detector_alone_weights(micro_run, tmp_path):
    out = tmp_path / "run"
    args = ("--detector", "pointpillars", "--ablation", "--train-crop", "given", "--out", str(out))
    result = micro_run(*args)
    assert result.exit_code == 0, result.output
    report = json.loads((out / "report.json").read_text())
    table = report["tables"]["branch_weights"]
    rows = {row[0]: row for row in table["rows"]}
    assert rows["`cod`"][1] == "paper" and rows["`cod_clean`"][1] == "none"
    for _name, _noise, tensors, equal, difference in rows.values():
        assert int(tensors) > 50 and equal == tensors and float(difference) == 0.0
    assert "Every COD training here holds the detector-alone weights" in table["caption"]
    assert any("--train-crop given" in note for note in report["plan"]["notes"])


def test_a_nan_weight_shows_as_nan_not_as_zero():
    lidar = _detector_state()
    cod = {BRANCH_PREFIX + k: v.clone() for k, v in lidar.items()}
    cod[BRANCH_PREFIX + "conv.weight"][0, 0] = float("nan")
    found = compare_branch(cod, lidar)
    assert found["equal"] == 2 and math.isnan(found["max_abs_difference"])
