"""What a training may write into, and what a resume may change (from a tester's report):
a user's config.toml or another log.jsonl in ``--out`` are kept and refused; a resume with
another learning rate or schedule is refused (torch restores the old ones, while config.toml
recorded the new); a resumed schedule that ends before the new step budget says so; a bad
validation split fails before training."""

from __future__ import annotations

import json
import math
import tomllib

import pytest

from cod_core.engine import train
from cod_core.engine.checkpoint import CheckpointError
from cod_core.engine.run_folder import CONFIG_HEADER
from cod_core.errors import CodInputError


def _lrs(out) -> list[float]:
    records = [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()]
    return [r["lr"] for r in records if r.get("type") == "train"]


def _printed_config(run_config) -> str:
    """What ``cod train --print-config`` gives: a resolved config, without the header."""
    from cod_core.engine import dump_toml

    return "# my edits\n" + dump_toml(run_config("optimization.max_steps=1"))


@pytest.mark.parametrize(
    ("name", "text", "message"),
    [
        (
            "config.toml",
            '# my notes\nbase = "tiny"\n[optimization]\nlr = 1e-3\n',
            "no training wrote",
        ),
        ("log.jsonl", "precious\n", "is no training's log"),
        ("config.toml", "printed", "no training wrote"),  # --print-config's, edited: no log
    ],
)
def test_a_new_training_keeps_files_no_training_wrote(run_config, tmp_path, name, text, message):
    text = _printed_config(run_config) if text == "printed" else text
    (tmp_path / name).write_text(text)
    with pytest.raises(CodInputError, match=message) as err:
        train(run_config("optimization.max_steps=1"), out_dir=tmp_path, progress=False)
    assert str(tmp_path / name) in str(err.value) and "\n" not in str(err.value)
    assert (tmp_path / name).read_text() == text
    assert not (tmp_path / "checkpoints").exists()


def test_a_failed_setup_keeps_the_log_of_the_run_it_would_replace(run_config, tmp_path):
    train(run_config("optimization.max_steps=1"), out_dir=tmp_path, progress=False)
    (tmp_path / "checkpoints" / "last.pt").unlink()  # as if it had stopped before saving
    log = (tmp_path / "log.jsonl").read_text()
    with pytest.raises(CodInputError, match="vall"):
        train(run_config("data.val_split='vall'"), out_dir=tmp_path, progress=False)
    assert (tmp_path / "log.jsonl").read_text() == log
    assert not list(tmp_path.glob(".log.jsonl*"))


def test_a_run_stopped_before_its_first_checkpoint_is_replaced(run_config, tmp_path):
    """Its own config.toml (with the header, or an older one without) and log are replaced."""
    train(run_config("optimization.max_steps=1"), out_dir=tmp_path, progress=False)
    config_text = (tmp_path / "config.toml").read_text()
    assert config_text.startswith(CONFIG_HEADER)
    assert tomllib.loads(config_text)["optimization"]["max_steps"] == 1
    (tmp_path / "checkpoints" / "last.pt").unlink()  # as if it had stopped before saving
    (tmp_path / "config.toml").write_text(config_text.removeprefix(CONFIG_HEADER))
    result = train(run_config("optimization.max_steps=2"), out_dir=tmp_path, progress=False)
    assert result.steps == 2 and len(_lrs(tmp_path)) == 2  # the old log's record is gone


@pytest.mark.parametrize(
    "change",
    ["optimization.lr=1e-5", "optimization.schedule='cosine'", "optimization.weight_decay=0.5"],
)
def test_a_resume_refuses_a_changed_optimizer_or_schedule(run_config, tmp_path, change):
    fixed = ("optimization.schedule='constant'", "optimization.max_steps=2")
    train(run_config(*fixed), out_dir=tmp_path, progress=False)
    key = change.split("=")[0]
    with pytest.raises(CheckpointError, match=rf"{key} is .* here and .* there") as err:
        train(run_config(*fixed, "optimization.max_steps=3", change), out_dir=tmp_path,
              progress=False, resume=True)  # fmt: skip
    assert "\n" not in str(err.value)
    # more steps with the same settings go on, at the constant schedule's learning rate
    again = train(run_config(*fixed, "optimization.max_steps=3"), out_dir=tmp_path,
                  progress=False, resume=True)  # fmt: skip
    assert again.steps == 3 and len(set(_lrs(tmp_path))) == 1


def test_a_resumed_schedule_shorter_than_the_new_budget_says_so(run_config, tmp_path, capsys):
    cosine = ("optimization.schedule='cosine'", "optimization.min_lr_factor=0.1")
    train(run_config(*cosine, "optimization.max_steps=2"), out_dir=tmp_path, progress=False)
    capsys.readouterr()
    train(run_config(*cosine, "optimization.max_steps=4"), out_dir=tmp_path, progress=False,
          resume=True)  # fmt: skip
    warned = capsys.readouterr().err
    assert "cosine schedule was planned for 2 steps; steps 3-4 keep its last learning rate" in (
        " ".join(warned.split())
    )
    lrs = _lrs(tmp_path)  # logged after each step: the next step's rate
    floor = 0.1 * run_config()["optimization"]["lr"]
    assert len(lrs) == 4 and all(math.isclose(lr, floor) for lr in lrs[1:]) and lrs[0] > floor


def test_a_resumed_schedule_longer_than_the_new_budget_says_so(run_config, tmp_path, capsys):
    cosine = ("optimization.schedule='cosine'", "optimization.max_steps=4")
    train(run_config(*cosine), out_dir=tmp_path, progress=False, stop_at_step=1)
    capsys.readouterr()
    train(run_config(*cosine, "optimization.max_steps=2"), out_dir=tmp_path, progress=False,
          resume=True)  # fmt: skip
    warned = " ".join(capsys.readouterr().err.split())
    assert "cosine schedule was planned for 4 steps; the run stops at step 2, at " in warned


def test_a_bad_validation_split_fails_before_training(run_config, tmp_path):
    with pytest.raises(CodInputError, match="vall"):
        train(run_config("data.val_split='vall'", "optimization.max_steps=2"), out_dir=tmp_path,
              progress=False)  # fmt: skip
    assert not (tmp_path / "log.jsonl").exists() or not _lrs(tmp_path)  # no step trained


def test_a_resume_that_rebuilds_another_model_says_how_to_resume(run_config, tmp_path):
    train(run_config("optimization.max_steps=1"), out_dir=tmp_path, progress=False)
    with pytest.raises(CheckpointError, match="checkpoint of another model: class_names") as err:
        train(run_config("optimization.max_steps=2", "model.class_names=['Car','Cyclist']"),
              out_dir=tmp_path, progress=False, resume=True)  # fmt: skip
    assert "--resume` without --config, --preset or --init reads the run's own config.toml" in (
        str(err.value)
    )


def test_a_second_training_into_a_folder_being_trained_fails_at_once(run_config, tmp_path):
    """Both passed the folder checks and wrote one checkpoints/last.pt (a reviewer's finding)."""
    from cod_core.engine.run_folder import holding_run

    busy = "another training is writing into this folder"
    with holding_run(tmp_path), pytest.raises(CodInputError, match=busy):  # as a training holds it
        train(run_config("optimization.max_steps=1"), out_dir=tmp_path, progress=False)
    assert not (tmp_path / "checkpoints").exists()
    assert train(run_config("optimization.max_steps=1"), out_dir=tmp_path, progress=False).steps


def test_a_resume_to_fewer_steps_than_done_is_refused_and_changes_nothing(run_config, tmp_path):
    train(run_config("optimization.max_steps=3"), out_dir=tmp_path, progress=False)
    config_text = (tmp_path / "config.toml").read_text()
    with pytest.raises(CheckpointError, match="at step 3 already and this budget ends at step 2"):
        train(run_config("optimization.max_steps=2"), out_dir=tmp_path, progress=False,
              resume=True)  # fmt: skip
    assert (tmp_path / "config.toml").read_text() == config_text
    # the same budget again (a finished run resumed): nothing to train, no error
    again = train(run_config("optimization.max_steps=3"), out_dir=tmp_path, progress=False,
                  resume=True)  # fmt: skip
    assert again.steps == 3


def test_a_resume_of_a_folder_without_a_checkpoint_says_so_and_creates_nothing(
    run_config, tmp_path
):
    missing = tmp_path / "typo run"
    with pytest.raises(CodInputError, match=r"holds no checkpoints/last\.pt to resume"):
        train(run_config(), out_dir=missing, progress=False, resume=True)
    assert not missing.exists()
