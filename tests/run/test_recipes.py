"""A detector's training recipe in ``cod run`` (``plan.TINY_RECIPES``): it reaches every training
of that detector's tiny run, no other detector's and not the GPU path; report.md names it; and
a run folder trained with another recipe is refused rather than silently reused."""

from __future__ import annotations

import json

import pytest

from cod_core.benchmark.configs import training_config
from cod_core.benchmark.plan import TINY_RECIPES, RunSettings, make_plan
from cod_core.benchmark.run_directory import atomic_write_json
from cod_core.benchmark.stages import BenchmarkRun, SettingsMismatchError
from cod_core.engine import load_run_config

DATA = {"dataset": "kitti", "root": "/data/synthetic"}
ENGINE_TINY_LR = load_run_config("tiny")["optimization"]["lr"]


def _lrs(plan) -> dict[str, float]:
    return {
        t.name: training_config(plan=plan, training=t, data=DATA)["optimization"]["lr"]
        for t in plan.trainings
    }


def test_pillarnet_trains_every_model_with_its_recipe():
    recipe_lr = TINY_RECIPES["pillarnet"]["optimization.lr"]
    assert recipe_lr != ENGINE_TINY_LR  # otherwise this test could not tell them apart
    for settings in (
        RunSettings(detector="pillarnet"),
        RunSettings(detector="pillarnet", quick=True),
    ):
        plan = make_plan(settings)
        assert _lrs(plan) == {"cod": recipe_lr, "image": recipe_lr, "lidar": recipe_lr}
        assert any("training recipe" in note and "optimization.lr" in note for note in plan.notes)


def test_other_detectors_and_the_gpu_path_keep_the_engine_config():
    plan = make_plan(RunSettings(detector="pointpillars"))
    assert set(_lrs(plan).values()) == {ENGINE_TINY_LR} and plan.recipe == {}
    assert not any("training recipe" in note for note in plan.notes)
    gpu = make_plan(RunSettings(detector="pillarnet", preset="kitti"))
    assert gpu.recipe == {}
    assert make_plan(RunSettings(detector="pillarnet", preset="kitti", quick=True)).recipe == {}
    kitti_lr = load_run_config("kitti")["optimization"]["lr"]
    assert set(_lrs(gpu).values()) == {kitti_lr}


def test_a_run_folder_trained_before_the_recipe_is_refused(tmp_path):
    plan = make_plan(RunSettings(detector="pillarnet"))
    old = plan.to_dict()
    del old["recipe"]  # as run.json was written before recipes existed
    (tmp_path / "run.json").write_text(json.dumps(old))
    with pytest.raises(SettingsMismatchError, match="another recipe"):
        BenchmarkRun(plan=plan, root=tmp_path, resume=False).check_settings()
    # a detector without a recipe: its old run folders stay valid
    plain = make_plan(RunSettings(detector="pointpillars"))
    old = plain.to_dict()
    del old["recipe"]
    (tmp_path / "run.json").write_text(json.dumps(old))
    BenchmarkRun(plan=plain, root=tmp_path, resume=False).check_settings()


def test_a_run_folder_with_the_same_recipe_is_accepted_and_another_refused(tmp_path):
    plan = make_plan(RunSettings(detector="pillarnet"))
    atomic_write_json(tmp_path / "run.json", plan.to_dict())  # the recipe's float through JSON
    BenchmarkRun(plan=plan, root=tmp_path, resume=False).check_settings()
    other = plan.to_dict()
    other["recipe"] = {"optimization.lr": ENGINE_TINY_LR}
    (tmp_path / "run.json").write_text(json.dumps(other))
    with pytest.raises(SettingsMismatchError, match="another recipe"):
        BenchmarkRun(plan=plan, root=tmp_path, resume=False).check_settings()


def test_the_report_note_says_whether_these_frames_chose_the_recipe():
    (note,) = [n for n in make_plan(RunSettings(detector="pillarnet")).notes if "recipe" in n]
    assert "never on these frames" in note
    tuned = make_plan(RunSettings(detector="pillarnet", data_seed=1))
    (note,) = [n for n in tuned.notes if "recipe" in n]
    assert "seed 1: these frames" in note


def test_a_data_root_of_any_spelling_reaches_every_training_as_it_is():
    """Quotes, a backslash and a character outside the BMP (json.dumps wrote it as surrogate
    escapes, which TOML refuses) in the root of ``cod run --data-root``."""
    root = '/data/o\'brien "x" b\\y 🚗'
    plan = make_plan(RunSettings(detector="pointpillars", quick=True))
    for training in plan.trainings:
        config = training_config(plan=plan, training=training, data={**DATA, "root": root})
        assert config["data"]["root"] == root
