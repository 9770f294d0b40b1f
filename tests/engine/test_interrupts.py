"""Interrupted runs: Ctrl-C in a ``cod train`` subprocess then ``--resume`` equals an
uninterrupted run; SIGKILL while a checkpoint is written leaves the previous one loadable;
``cod predict`` killed mid-run leaves no partial result file."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
import torch

from cod_core.engine import load_run_config, train
from cod_core.engine.checkpoint import read_checkpoint

ENV = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
TIMEOUT = 300


def _train_args(root: Path, out: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "cod_core.engine.train", "--lidar-only", "--data-root",
            str(root), "--set", "data.options.frames=10", "--max-steps", "12", "--workers", "1",
            "--set", "eval.every_epochs=0", "--set", "runtime.log_every=1", "--out", str(out),
            "--no-progress", *extra]  # fmt: skip


def _wait_for(condition, what: str, process: subprocess.Popen) -> None:
    deadline = time.monotonic() + TIMEOUT
    while not condition():
        if process.poll() is not None:
            _out, err = process.communicate()
            pytest.fail(f"process ended (exit {process.returncode}) before {what}: {err[-2000:]}")
        if time.monotonic() > deadline:
            process.kill()
            pytest.fail(f"timed out waiting for {what}")
        time.sleep(0.05)


def _train_lines(out: Path) -> int:
    log = out / "log.jsonl"
    return log.read_text().count('"type": "train"') if log.is_file() else 0


@pytest.mark.parametrize(
    ("signum", "whole_group"),
    [(signal.SIGINT, True), pytest.param(signal.SIGTERM, False, marks=pytest.mark.slow)],
    ids=["ctrl-c-in-a-terminal", "sigterm"],
)
def test_ctrl_c_then_resume_equals_an_uninterrupted_run(
    synthetic_root, tmp_path, signum, whole_group
):
    """A terminal's Ctrl-C reaches the whole process group: the DataLoader worker too."""
    out = tmp_path / "cut"
    process = subprocess.Popen(_train_args(synthetic_root, out), env=ENV, text=True,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               start_new_session=True)  # fmt: skip
    _wait_for(lambda: _train_lines(out) >= 3, "three logged steps", process)
    if whole_group:
        os.killpg(process.pid, signum)
    else:
        process.send_signal(signum)
    _, err = process.communicate(timeout=TIMEOUT)
    assert process.returncode == 130, err
    assert "stopped at step" in err and "--resume" in err and "Traceback" not in err
    stopped_at = read_checkpoint(out / "checkpoints" / "last.pt")["step"]
    assert 3 <= stopped_at < 12
    resumed = subprocess.run(_train_args(synthetic_root, out, "--resume"), env=ENV, text=True,
                             capture_output=True, timeout=TIMEOUT)  # fmt: skip
    assert resumed.returncode == 0, resumed.stderr
    config = load_run_config(out / "config.toml")
    full = train(config, out_dir=tmp_path / "full", progress=False)
    a, b = read_checkpoint(full.last_checkpoint), read_checkpoint(out / "checkpoints" / "last.pt")
    assert a["step"] == b["step"] == 12
    for name, value in a["model"].items():
        torch.testing.assert_close(b["model"][name], value, rtol=0, atol=1e-6)


_KILL_DURING_SECOND_CHECKPOINT = """
import os, sys, time
real_fsync = os.fsync
calls = []
def fsync(fd):
    name = os.readlink(f"/proc/self/fd/{fd}")
    if ".last.pt." in name:
        calls.append(name)
        if len(calls) == 2:  # the second checkpoint: its data is in the temporary file
            print("writing", name, flush=True)
            time.sleep(600)
    real_fsync(fd)
os.fsync = fsync
from cod_core.engine import load_run_config, train
config = load_run_config("tiny", overrides=sys.argv[2:])
train(config, out_dir=sys.argv[1], progress=False)
"""


def test_sigkill_while_writing_a_checkpoint_leaves_the_previous_one(synthetic_root, tmp_path):
    overrides = ["model.kind=lidar", f"data.root='{synthetic_root}'", "data.options.frames=10",
                 "optimization.max_steps=8", "runtime.num_workers=0", "eval.every_epochs=0",
                 "eval.precise_bn_frames=0"]  # fmt: skip
    process = subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(_KILL_DURING_SECOND_CHECKPOINT), str(tmp_path),
         *overrides],
        env=ENV, text=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    )  # fmt: skip
    line = process.stdout.readline()
    assert line.startswith("writing"), process.stderr.read()[-2000:]
    process.send_signal(signal.SIGKILL)
    process.wait(timeout=TIMEOUT)
    state = read_checkpoint(tmp_path / "checkpoints" / "last.pt")
    assert state["step"] == 4  # the epoch-1 checkpoint, intact
    leftovers = list((tmp_path / "checkpoints").glob(".last.pt.*.tmp"))
    assert leftovers and leftovers[0].stat().st_size > 0  # the killed write went elsewhere


_SLOW_PREDICT = """
import sys, time
import cod_core.engine.result_files as result_files
real = result_files.write_kitti_file
def slow(path, objects):
    written = real(path, objects)
    print("wrote", path, flush=True)
    time.sleep(600)
    return written
result_files.write_kitti_file = slow
from cod_core.engine import predict
predict(checkpoint=sys.argv[1], out_dir=sys.argv[2], method="projection", progress=False,
        num_workers=0)
"""


def test_predict_killed_mid_run_leaves_no_partial_result(synthetic_root, tmp_path):
    config = load_run_config("tiny", overrides=[
        "model.kind=lidar", f"data.root='{synthetic_root}'", "data.options.frames=10",
        "optimization.max_steps=1", "runtime.num_workers=0", "eval.every_epochs=0",
    ])  # fmt: skip
    checkpoint = train(config, out_dir=tmp_path / "run", progress=False).last_checkpoint
    out = tmp_path / "out"
    for attempt in ("fresh folder", "folder with earlier results"):
        before = {p.name: p.read_bytes() for p in (out / "data").glob("*.txt")}
        process = subprocess.Popen(
            [sys.executable, "-c", textwrap.dedent(_SLOW_PREDICT), str(checkpoint), str(out)],
            env=ENV, text=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        )  # fmt: skip
        line = process.stdout.readline()
        assert line.startswith("wrote"), f"{attempt}: {process.stderr.read()[-2000:]}"
        process.send_signal(signal.SIGKILL)
        process.wait(timeout=TIMEOUT)
        after = {p.name: p.read_bytes() for p in (out / "data").glob("*.txt")}
        assert after == before, attempt  # nothing new, nothing half-written
        if not before:
            from cod_core.engine import predict

            predict(checkpoint=checkpoint, out_dir=out, method="projection", progress=False)
            assert sorted(p.name for p in (out / "data").glob("*.txt")) == ["000008.txt",
                                                                           "000009.txt"]  # fmt: skip
