"""``cod run`` is resumable: an interrupted run keeps its finished stages, and ``--resume``
continues an interrupted training from its checkpoint instead of starting it again."""

from __future__ import annotations

import json

import pytest

from cod_core.benchmark import configs as configs_module
from cod_core.benchmark.stages import BenchmarkRun


def _cod_training_stopped_after_one_step(out):
    """A quick run folder whose data stage is done and whose COD training stopped after one
    step, as Ctrl-C stops it; returns (the run, the training's result)."""
    from cod_core.benchmark.plan import RunSettings, make_plan
    from cod_core.engine import train

    plan = make_plan(RunSettings(detector="pointpillars", quick=True))
    run = BenchmarkRun(plan=plan, root=out)
    out.mkdir()
    run.check_settings()
    data = run.stage_data()
    run.dir.mark_done("data", seconds=0.0, outputs=data)
    config = run.training_config(plan.training("cod"), data)
    return run, train(config, out_dir=run.training_dir("cod"), progress=False, stop_at_step=1)


def _log_steps(log):
    return [
        (r["type"], r["step"])
        for r in map(json.loads, log.read_text().splitlines())
        if r["type"] in ("train", "stopped")
    ]


def test_interrupted_after_training_then_completed(micro_run, run_to_training, tmp_path):
    out = tmp_path / "run"
    first = run_to_training("--detector", "pointpillars", "--out", str(out))
    assert first.exit_code == 130, first.output
    assert "interrupted: finished stages are kept" in first.output
    assert (out / "stages" / "train.json").is_file()
    assert not (out / "stages" / "predict.json").exists()
    checkpoint = out / "train" / "cod" / "checkpoints" / "last.pt"
    stamp = checkpoint.stat().st_mtime_ns

    second = micro_run("--detector", "pointpillars", "--out", str(out))
    assert second.exit_code == 0, second.output
    assert "train: done before" in second.output
    assert checkpoint.stat().st_mtime_ns == stamp  # not trained again
    assert (out / "report.json").is_file() and (out / "stages" / "report.json").is_file()


@pytest.mark.slow
def test_resume_continues_an_interrupted_training(micro_run, tmp_path, monkeypatch):
    """The COD training stops after one of its steps (as Ctrl-C stops it); ``--resume`` goes on
    from that checkpoint: the log has no second step 1, and the run completes."""
    original = configs_module.training_overrides
    monkeypatch.setattr(
        configs_module,
        "training_overrides",
        lambda **kw: [*original(**kw), "runtime.log_every=1", "optimization.max_steps=3"],
    )
    out = tmp_path / "run"
    run, stopped = _cod_training_stopped_after_one_step(out)
    assert stopped.interrupted and stopped.steps == 1

    result = micro_run("--detector", "pointpillars", "--out", str(out), "--resume")
    assert result.exit_code == 0, result.output
    steps = _log_steps(run.training_dir("cod") / "log.jsonl")
    assert steps[:2] == [("train", 1), ("stopped", 1)]
    assert [s for kind, s in steps[2:] if kind == "train"] == [2, 3]
    marker = json.loads((out / "stages" / "train.cod.json").read_text())
    assert marker["steps"] == 3


def test_a_moved_run_folder_is_finished_from_another_directory(micro_run, tmp_path, monkeypatch):
    """The markers record the paths of the directory a stage ran in; a run folder moved
    elsewhere, run again from another working directory, still finds its report and files."""
    monkeypatch.chdir(tmp_path)
    first = micro_run("--detector", "pointpillars", "--out", "runs/first")  # a relative --out
    assert first.exit_code == 0, first.output
    moved = tmp_path / "elsewhere" / "moved"
    moved.parent.mkdir()
    (tmp_path / "runs" / "first").rename(moved)
    stamp = (moved / "report.json").stat().st_mtime_ns

    monkeypatch.chdir(moved.parent)
    second = micro_run("--detector", "pointpillars", "--out", "moved")
    assert second.exit_code == 0, second.output
    assert "report: done before" in second.output
    assert (moved / "report.json").stat().st_mtime_ns == stamp  # nothing made again
    printed = " ".join(second.output.split())
    assert "report: moved/report.md" in printed and "runs/first" not in printed
    assert "gallery: moved/gallery" in printed


def test_without_resume_an_interrupted_training_starts_again(micro_run, tmp_path):
    """Ctrl-C during a training, then the same command again: the training starts over, as the
    message says (before, the engine refused its folder: "already holds a run")."""
    out = tmp_path / "run"
    run, stopped = _cod_training_stopped_after_one_step(out)
    assert stopped.interrupted

    result = micro_run("--detector", "pointpillars", "--out", str(out))
    assert result.exit_code == 0, result.output
    assert "an unfinished training is in" in " ".join(result.output.split())
    steps = _log_steps(run.training_dir("cod") / "log.jsonl")
    assert ("stopped", 1) not in steps and steps[0][1] >= 1  # a fresh log, no resumed part
