"""``cod run --train-crop``: how COD's training crops the points under its noise augmentation.
The default (``noisy``, through the noisy calibration) is what every run before had; ``given``
reaches every training's engine config and the report's notes, names its own run folder, and a
folder made with the other crop is refused instead of resumed."""

from __future__ import annotations

import json

import pytest

from cod_core.benchmark.configs import training_config
from cod_core.benchmark.plan import RunSettings, make_plan
from cod_core.benchmark.stages import BenchmarkRun, SettingsMismatchError
from cod_core.cli.run import default_out

DATA = {"dataset": "kitti", "root": "/data/synthetic"}


@pytest.mark.parametrize("crop", ["noisy", "given"])
@pytest.mark.parametrize("preset", ["tiny", "kitti"])
def test_the_crop_reaches_every_training(crop, preset):
    plan = make_plan(RunSettings(detector="pillarnet", ablation=True, preset=preset,
                                 train_crop=crop))  # fmt: skip
    noises = set()
    for training in plan.trainings:
        config = training_config(plan=plan, training=training, data=DATA)
        assert config["data"]["train_crop"] == crop, training.name
        noises.add(config["data"]["calibration_noise"])
    assert "paper" in noises  # COD's noise augmentation is on either way
    told = [n for n in plan.notes if "--train-crop given" in n]
    assert len(told) == (crop == "given")


def test_the_given_crop_has_its_own_folder_and_an_old_folder_is_refused(tmp_path):
    assert str(default_out("pillarnet", dataset="kitti", preset="tiny", quick=False)) == (
        "runs/pillarnet"
    )
    given_out = default_out("pillarnet", dataset="kitti", preset="tiny", quick=False,
                            train_crop="given")  # fmt: skip
    assert str(given_out) == "runs/pillarnet-given-crop"
    old = make_plan(RunSettings(detector="pillarnet")).to_dict()
    del old["settings"]["train_crop"]  # a run.json written before the option existed
    (tmp_path / "run.json").write_text(json.dumps(old))
    BenchmarkRun(plan=make_plan(RunSettings(detector="pillarnet")), root=tmp_path).check_settings()
    given = make_plan(RunSettings(detector="pillarnet", train_crop="given"))
    with pytest.raises(SettingsMismatchError, match="train_crop differ"):
        BenchmarkRun(plan=given, root=tmp_path).check_settings()
