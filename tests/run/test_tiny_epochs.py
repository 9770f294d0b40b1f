"""A detector's training length in ``cod run`` (``plan.TINY_EPOCHS``): it reaches every model of
that detector's tiny run and no other detector's; ``--epochs``, ``--quick`` and the GPU path are
untouched; report.md's notes name it; and a run folder trained for another length is refused."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from cod_core.benchmark.configs import training_config
from cod_core.benchmark.plan import BUDGETS, TINY_EPOCHS, RunSettings, make_plan
from cod_core.benchmark.stages import BenchmarkRun, SettingsMismatchError

DATA = {"dataset": "kitti", "root": "/data/synthetic"}


def _max_steps(plan) -> dict[str, int]:
    return {
        t.name: training_config(plan=plan, training=t, data=DATA)["optimization"]["max_steps"]
        for t in plan.trainings
    }


def test_pillarnet_trains_every_model_for_its_epochs():
    tiny = BUDGETS["tiny"]
    epochs = TINY_EPOCHS["pillarnet"]
    steps = epochs * tiny.train_frames // tiny.batch_size
    assert steps != tiny.cod_steps  # otherwise this test could not tell them apart
    for dataset in ("kitti", "dair-v2x-i"):
        plan = make_plan(RunSettings(detector="pillarnet", dataset=dataset, ablation=True))
        assert plan.budget.cod_epochs == epochs
        assert _max_steps(plan) == dict.fromkeys(("cod", "cod_clean", "image", "lidar"), steps)


def test_other_detectors_and_explicit_epochs_keep_their_budget():
    tiny = BUDGETS["tiny"]
    plain = make_plan(RunSettings(detector="pointpillars"))
    assert set(_max_steps(plain).values()) == {tiny.cod_steps}
    assert not any("training length" in note for note in plain.notes)
    eight = make_plan(RunSettings(detector="pillarnet", epochs=8))
    assert set(_max_steps(eight).values()) == {8 * tiny.train_frames // tiny.batch_size}
    assert not any("training length" in note for note in eight.notes)
    quick = make_plan(RunSettings(detector="pillarnet", quick=True))
    assert quick.budget == BUDGETS["quick"]
    gpu = make_plan(RunSettings(detector="pillarnet", preset="kitti"))
    assert gpu.budget == make_plan(RunSettings(detector="pointpillars", preset="kitti")).budget


def test_the_note_names_the_length_and_whether_these_frames_chose_it():
    (note,) = [n for n in make_plan(RunSettings(detector="pillarnet")).notes if "length" in n]
    assert note.startswith("pillarnet's training length, every model: 12 epochs (960 steps;")
    assert "other detectors train 8 epochs;" in note and "never on these frames" in note
    tuned = make_plan(RunSettings(detector="pillarnet", data_seed=1))
    (note,) = [n for n in tuned.notes if "length" in n]
    assert "seed 1: these frames" in note
    # the epochs count the synthetic train split: a --data-root run is told its steps only
    real = make_plan(RunSettings(detector="pillarnet", data_root=Path("/data/kitti")))
    (note,) = [n for n in real.notes if "length" in n]
    assert note.startswith("pillarnet's training length, every model: 960 steps (")
    assert "epochs" not in note and "train 640 steps;" in note


def test_a_run_folder_trained_for_the_old_length_is_refused(tmp_path):
    plan = make_plan(RunSettings(detector="pillarnet"))
    old = plan.to_dict()
    old["budget"] = {**old["budget"], "cod_steps": 640, "image_steps": 640, "lidar_steps": 640}
    (tmp_path / "run.json").write_text(json.dumps(old))
    with pytest.raises(
        SettingsMismatchError,
        match=r"another budget \(640 steps per model, this version's default is 960\)",
    ):
        BenchmarkRun(plan=plan, root=tmp_path, resume=False).check_settings()
    (tmp_path / "run.json").write_text(json.dumps(plan.to_dict()))
    BenchmarkRun(plan=plan, root=tmp_path, resume=False).check_settings()


def test_under_all_a_longer_detector_trains_its_own_rt_detr(tmp_path, monkeypatch):
    """--detector all shares one separate RT-DETR among detectors trained alike; PillarNet's
    length alone (its recipe set aside) makes its RT-DETR a training of its own."""
    from cod_core.benchmark import plan as plan_module
    from cod_core.benchmark.side_by_side import training_key

    monkeypatch.setattr(plan_module, "TINY_RECIPES", {})
    runs = {
        name: BenchmarkRun(plan=make_plan(RunSettings(detector=name)), root=tmp_path / name)
        for name in ("pointpillars", "second", "pillarnet")
    }
    keys = {name: training_key(run, run.plan.training("image"), DATA) for name, run in runs.items()}
    assert keys["pointpillars"] == keys["second"] != keys["pillarnet"]
