"""Stage markers of a run directory and the synthetic-data cache of ``cod run``."""

from __future__ import annotations

import json

import pytest

from cod_core.benchmark.run_directory import STAGES, RunDirectory, atomic_write_text
from cod_core.benchmark.synthetic_cache import ensure_synthetic, synthetic_key


def test_marker_written_last_and_read_back(tmp_path):
    run = RunDirectory(root=tmp_path / "run")
    assert not run.is_done("data")
    run.mark_done("data", seconds=1.25, outputs={"root": "/x"})
    assert run.is_done("data")
    marker = run.read_marker("data")
    assert marker["outputs"] == {"root": "/x"} and marker["seconds"] == 1.25
    assert run.stage_seconds() == {"data": 1.25}
    assert not list((tmp_path / "run" / "stages").glob("*.tmp"))


def test_damaged_marker_counts_as_not_done(tmp_path):
    run = RunDirectory(root=tmp_path)
    run.marker_path("train").parent.mkdir(parents=True)
    run.marker_path("train").write_text("{not json", encoding="utf-8")
    assert not run.is_done("train")


def test_invalidate_from_removes_later_stages_only(tmp_path):
    run = RunDirectory(root=tmp_path)
    for stage in STAGES:
        run.mark_done(stage, seconds=0.0, outputs={})
    assert run.invalidate_from("predict") == ["predict", "evaluate", "report"]
    assert [s for s in STAGES if run.is_done(s)] == ["data", "train"]


def test_atomic_write_leaves_old_file_on_failure(tmp_path, monkeypatch):
    target = tmp_path / "report.md"
    atomic_write_text(target, "old")

    def broken_replace(*_args):
        raise OSError("disk full")

    monkeypatch.setattr("cod_core.benchmark.run_directory.os.replace", broken_replace)
    with pytest.raises(OSError):
        atomic_write_text(target, "new")
    assert target.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report.md"]


def test_synthetic_key_covers_every_option():
    base = {"format": "kitti", "frames": 4, "seed": 0, "split": {"train": 3, "val": 1}}
    keys = {
        synthetic_key(base),
        synthetic_key({**base, "seed": 1}),
        synthetic_key({**base, "frames": 5, "split": {"train": 4, "val": 1}}),
        synthetic_key({**base, "split": {"train": 2, "val": 2}}),
        synthetic_key({**base, "format": "dair-v2x-i"}),
        synthetic_key({**base, "cars": (1, 2)}),
    }
    assert len(keys) == 6
    assert synthetic_key(dict(reversed(list(base.items())))) == synthetic_key(base)


def test_synthetic_set_generated_once_then_cached(tmp_path):
    options = {"format": "kitti", "frames": 2, "seed": 3, "split": {"train": 1, "val": 1}}
    calls = []
    folder, generated = ensure_synthetic(
        options, root=tmp_path, on_frame=lambda d, t: calls.append((d, t))
    )
    assert generated and calls[-1] == (2, 2)
    assert (folder / "ImageSets" / "val.txt").read_text().split() == ["000001"]
    stamp = (folder / "training" / "velodyne" / "000000.bin").stat().st_mtime_ns
    again, generated_again = ensure_synthetic(options, root=tmp_path)
    assert again == folder and not generated_again
    assert (folder / "training" / "velodyne" / "000000.bin").stat().st_mtime_ns == stamp
    assert json.loads((folder / "cod_cache.json").read_text())["options"]["seed"] == 3


def test_interrupted_generation_leaves_no_set(tmp_path, monkeypatch):
    options = {"format": "kitti", "frames": 3, "seed": 0, "split": {"train": 2, "val": 1}}

    def interrupt(done, _total):
        if done == 1:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        ensure_synthetic(options, root=tmp_path, on_frame=interrupt)
    assert list((tmp_path / "synthetic").iterdir()) == []


def test_a_dataset_root_a_results_folder_or_a_file_is_no_run_folder(tmp_path, kitti_samples):
    """``cod run --out`` at a dataset root wrote run.json, stages/ and train/ into it; a folder
    under a file gave a traceback. Both are one line now, and nothing is written."""
    import shutil
    import subprocess
    import sys
    from pathlib import Path

    from cod_core.benchmark.run_directory import check_run_folder
    from cod_core.errors import CodInputError

    root = tmp_path / "kitti"
    shutil.copytree(kitti_samples, root)
    results = tmp_path / "results"
    (results / "data").mkdir(parents=True)
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    for folder, says in ((root, "holds training"), (results, "holds data"),
                         (a_file, "is not a folder")):  # fmt: skip
        with pytest.raises(CodInputError, match=says):
            check_run_folder(folder)
    check_run_folder(tmp_path / "new")  # absent: fine
    cod = str(Path(sys.executable).parent / "cod")
    for out, says in ((root, f"error: {root}: holds training"),
                      (a_file / "sub", f"error: {a_file / 'sub'}: Not a directory")):  # fmt: skip
        result = subprocess.run([cod, "run", "--quick", "--out", str(out)], capture_output=True,
                                text=True, timeout=300)  # fmt: skip
        assert result.returncode == 1 and says in result.stderr, result.stderr[-2000:]
        assert "Traceback" not in result.stderr
    assert sorted(p.name for p in root.iterdir()) == ["training"]


def test_a_run_folder_is_not_finished_on_changed_split_lists(tmp_path, kitti_samples):
    """``cod data split --force`` between two ``cod run`` with the same ``--out``: before, every
    stage was skipped and the old report printed as current, although the new val split held
    frames the models trained on."""
    import shutil

    from cod_core.benchmark.plan import RunSettings, make_plan
    from cod_core.benchmark.stages import BenchmarkRun
    from cod_core.errors import CodInputError

    root = tmp_path / "kitti"
    shutil.copytree(kitti_samples, root)
    (root / "ImageSets").mkdir()
    (root / "ImageSets" / "train.txt").write_text("000000\n000001\n000002\n000003\n")
    (root / "ImageSets" / "val.txt").write_text("000004\n000005\n")
    settings = RunSettings(detector="pointpillars", quick=True, dataset="kitti",
                           data_root=str(root))  # fmt: skip
    out = tmp_path / "run"
    out.mkdir()
    BenchmarkRun(plan=make_plan(settings), root=out).check_settings()
    BenchmarkRun(plan=make_plan(settings), root=out).check_settings()  # unchanged: fine
    (root / "ImageSets" / "val.txt").write_text("000001\n000005\n")
    with pytest.raises(CodInputError, match="other split lists of --data-root"):
        BenchmarkRun(plan=make_plan(settings), root=out).check_settings()


def test_a_stage_and_a_training_count_the_time_of_their_interrupted_sessions(tmp_path, monkeypatch):
    """A run interrupted, then resumed: before, the report gave the last session's time only
    (a 40-step training of 25 s reported as 6 s)."""
    import time
    from types import SimpleNamespace

    import cod_core.engine
    from cod_core.benchmark.jobs import train_job
    from cod_core.benchmark.plan import RunSettings, make_plan
    from cod_core.benchmark.stages import BenchmarkRun

    run = BenchmarkRun(plan=make_plan(RunSettings(detector="pointpillars", quick=True)),
                       root=tmp_path / "run")  # fmt: skip
    run.root.mkdir()

    def interrupted():
        time.sleep(0.2)
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run._stage("predict", interrupted)
    run._stage("predict", lambda: {})
    assert run.dir.read_marker("predict")["seconds"] >= 0.2

    sessions = iter([True, False])  # the first session stops early, the second finishes

    def fake_train(config, *, out_dir, resume, progress):
        time.sleep(0.2)
        return SimpleNamespace(interrupted=next(sessions), steps=2, last_checkpoint=out_dir,
                               best_checkpoint=None)  # fmt: skip

    monkeypatch.setattr(cod_core.engine, "train", fake_train)
    out, done = tmp_path / "train", tmp_path / "done.json"
    out.mkdir()
    with pytest.raises(KeyboardInterrupt):
        train_job(base="tiny", overrides=[], out_dir=str(out), resume=False, done_file=str(done))
    train_job(base="tiny", overrides=[], out_dir=str(out), resume=True, done_file=str(done))
    assert json.loads(done.read_text())["seconds"] >= 0.4
