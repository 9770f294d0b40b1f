"""``python -m cod_core.engine.launch`` (what ``cod train --devices N`` and ``cod run --devices N``
start): torchrun whose failed launch is one line with the failed process's exit status, and
``cod train`` processes that report another process's failure in one line, not a traceback."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

TIMEOUT = 180

_WORKER = """
import os, signal, sys, time
rank, mode = int(os.environ["RANK"]), sys.argv[1]
if mode == "ok":
    sys.exit(0)
if rank == 0:
    if mode == "exit":
        print("rank 0: Error: the reason", file=sys.stderr)
        sys.exit(3)
    os.kill(os.getpid(), signal.SIGKILL)
time.sleep(60)  # rank 1 waits until torchrun stops it
"""


def _launch(tmp_path: Path, mode: str) -> subprocess.CompletedProcess:
    script = tmp_path / "worker.py"
    script.write_text(textwrap.dedent(_WORKER))
    command = [sys.executable, "-m", "cod_core.engine.launch", "--standalone",
               "--nproc-per-node=2", str(script), mode]  # fmt: skip
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.run(command, env=env, text=True, capture_output=True, timeout=TIMEOUT)


@pytest.mark.parametrize(
    ("mode", "status", "says"),
    [("exit", 3, "the process of rank 0 exited with status 3"),
     ("kill", 128 + 9, "the process of rank 0 was killed by SIGKILL")],
)  # fmt: skip
def test_a_failed_process_ends_the_launch_in_one_line_with_its_status(tmp_path, mode, status, says):
    result = _launch(tmp_path, mode)
    assert result.returncode == status, result.stderr[-2000:]
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert lines[-1].startswith(f"torchrun: {says}"), result.stderr[-2000:]
    assert "Traceback" not in result.stderr and "ChildFailedError" not in result.stderr
    if mode == "exit":
        assert "rank 0: Error: the reason" in result.stderr  # the worker's own message stays


def test_a_launch_whose_processes_succeed_exits_0(tmp_path):
    result = _launch(tmp_path, "ok")
    assert result.returncode == 0 and "torchrun:" not in result.stderr, result.stderr[-2000:]


def test_cod_train_devices_2_fails_on_rank_0_in_three_lines(synthetic_root, tmp_path):
    """Rank 0 refuses the data (the synthetic set was generated with other options) while rank
    1 waits for it in a barrier: rank 0's one-line error, rank 1's line saying it stopped with
    it, torchrun's line; before, rank 1's traceback and torch's failure report followed. (Rank
    1's line is missing when torchrun's SIGTERM reaches rank 1 before its collective fails.)"""
    command = [str(Path(sys.executable).parent / "cod"), "train", "--lidar-only", "--data-root",
               str(synthetic_root), "--set", "data.options.frames=11", "--max-steps", "1",
               "--workers", "0", "--devices", "2", "--out", str(tmp_path / "run"), "--no-progress"]  # fmt: skip
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    result = subprocess.run(command, env=env, text=True, capture_output=True, timeout=TIMEOUT)
    assert result.returncode == 1
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    expected = (f"Error: {synthetic_root}: holds a synthetic set",
                "Error: rank 1: stopped: another process of this run stopped first",
                "torchrun: the process of rank 0 exited with status 1")  # fmt: skip
    said = [next((e for e in expected if line.startswith(e)), line) for line in lines]
    assert set(said) <= set(expected), result.stderr[-3000:]
    assert said.count(expected[0]) == said.count(expected[2]) == 1, result.stderr[-3000:]
    assert said.count(expected[1]) <= 1 and said[-1] == expected[2], result.stderr[-3000:]
