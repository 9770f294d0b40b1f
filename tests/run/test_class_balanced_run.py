"""``cod run --class-balanced``: every training samples class-balanced frames (CBGS), in a run
folder of its own; run folders made before the setting existed stay valid."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from click.testing import CliRunner

from cod_core.benchmark.configs import training_config
from cod_core.benchmark.plan import RunSettings, make_plan
from cod_core.benchmark.stages import BenchmarkRun, SettingsMismatchError
from cod_core.cli import run as run_cli
from cod_core.cli.main import cli

DATA = {"dataset": "kitti", "root": "/data/synthetic"}


class StopBeforeWorkError(Exception):
    """Raised by the stand-in of _make_run: the settings are known, nothing runs."""


def _settings_of(args, monkeypatch) -> tuple[RunSettings, Path]:
    """The RunSettings and folder the command line builds (nothing runs)."""
    seen = {}

    def capture(settings, out, resume):
        seen["settings"], seen["out"] = settings, out
        raise StopBeforeWorkError

    monkeypatch.setattr(run_cli, "_make_run", capture)
    with pytest.raises(StopBeforeWorkError):
        CliRunner().invoke(cli, ["run", *args], catch_exceptions=False)
    return seen["settings"], seen["out"]


def test_the_flag_reaches_every_training_and_names_its_folder(monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)  # the command reads runs/<name> before it builds a run
    settings, out = _settings_of(["--detector", "pillarnet", "--class-balanced"], monkeypatch)
    assert settings.class_balanced and out == Path("runs/pillarnet-balanced")
    plan = make_plan(settings)
    assert any("class-balanced" in note for note in plan.notes)  # report.md says so
    for training in plan.trainings:
        config = training_config(plan=plan, training=training, data=DATA)
        assert config["data"]["class_balanced"] is True, training.name
    plain, out = _settings_of(["--detector", "pillarnet"], monkeypatch)
    assert not plain.class_balanced and out == Path("runs/pillarnet")
    plan = make_plan(plain)
    assert not any("class-balanced" in note for note in plan.notes)
    assert not any(
        training_config(plan=plan, training=t, data=DATA)["data"]["class_balanced"]
        for t in plan.trainings
    )


def test_a_run_folder_from_before_the_setting_is_still_the_default(tmp_path):
    plan = make_plan(RunSettings(detector="pillarnet"))
    old = plan.to_dict()
    del old["settings"]["class_balanced"]  # as run.json was written before the setting
    (tmp_path / "run.json").write_text(json.dumps(old))
    BenchmarkRun(plan=plan, root=tmp_path, resume=False).check_settings()  # accepted
    balanced = make_plan(RunSettings(detector="pillarnet", class_balanced=True))
    with pytest.raises(SettingsMismatchError, match="class_balanced differ"):
        BenchmarkRun(plan=balanced, root=tmp_path, resume=False).check_settings()
