"""Distributed training on the CPU (gloo): two processes on B frames each take the same step as
one process on 2B frames, only rank 0 writes, a resumed run reaches the uninterrupted weights,
and a rank whose batch has no point neither hangs nor stops the others."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import torch

from cod_core.engine.checkpoint import read_checkpoint
from cod_core.engine.trainer import seed_everything

sys.path.insert(0, str(Path(__file__).parent))
from standin_detector import StandInDetector

TIMEOUT = 300
_RUN = """
import sys
sys.path.insert(0, {tests!r})
import standin_detector
from cod_core.plugins import registry
registry().register(standin_detector, name="engine-standin-plugin")
from cod_core.engine import load_run_config, train
config = load_run_config("tiny", overrides=sys.argv[2:])
train(config, out_dir=sys.argv[1], progress=False)
"""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _overrides(root: Path, batch_size: int) -> list[str]:
    return ["model.kind=lidar", "model.detector=engine-standin", f"data.root='{root}'",
            "data.options.frames=10", f"optimization.batch_size={batch_size}",
            "optimization.max_steps=1", "optimization.grad_clip=0.0", "runtime.num_workers=0",
            "runtime.log_every=1", "eval.every_epochs=0", "eval.precise_bn_frames=0"]  # fmt: skip


def _launch(out_dirs: list[Path], overrides: list[str]) -> None:
    script = textwrap.dedent(_RUN).format(tests=str(Path(__file__).parent))
    world, port = len(out_dirs), _free_port()
    processes = []
    for rank, out in enumerate(out_dirs):
        env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
               "OPENBLAS_NUM_THREADS": "1", "WORLD_SIZE": str(world), "RANK": str(rank),
               "LOCAL_RANK": str(rank), "MASTER_ADDR": "127.0.0.1", "MASTER_PORT": str(port)}  # fmt: skip
        if world == 1:
            for key in ("WORLD_SIZE", "RANK", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT"):
                env.pop(key)
        processes.append(subprocess.Popen([sys.executable, "-c", script, str(out), *overrides],
                                          env=env, text=True, stderr=subprocess.PIPE))  # fmt: skip
    for rank, process in enumerate(processes):
        _, err = process.communicate(timeout=TIMEOUT)
        assert process.returncode == 0, f"rank {rank}: {err[-3000:]}"


def _losses(out: Path) -> list[float]:
    lines = (out / "log.jsonl").read_text().splitlines()
    return [r["loss"] for r in map(json.loads, lines) if r["type"] == "train"]


def test_two_gloo_processes_equal_one_process_on_the_global_batch(synthetic_root, tmp_path):
    single = tmp_path / "single"
    _launch([single], _overrides(synthetic_root, batch_size=4))
    ranks = [tmp_path / "rank0", tmp_path / "rank1"]
    _launch(ranks, _overrides(synthetic_root, batch_size=2))
    assert not ranks[1].exists()  # rank 1 wrote nothing
    a = read_checkpoint(single / "checkpoints" / "last.pt")
    b = read_checkpoint(ranks[0] / "checkpoints" / "last.pt")
    assert a["step"] == b["step"] == 1
    seed_everything(int(a["config"]["seed"]))
    initial = StandInDetector(class_names=("Car",)).state_dict()
    moved = max(float((a["model"][k] - v).abs().max()) for k, v in initial.items())
    assert moved > 1e-4  # the step changed the weights, so equality below means something
    for name, value in a["model"].items():
        torch.testing.assert_close(b["model"][name], value, rtol=0, atol=1e-5)
    assert _losses(ranks[0]) == pytest.approx(_losses(single), abs=1e-6)  # global-batch loss


@pytest.mark.slow
def test_cod_train_devices_2_launches_torchrun_and_rank0_writes(synthetic_root, tmp_path):
    out = tmp_path / "run"
    result = subprocess.run(
        [str(Path(sys.executable).parent / "cod"), "train", "--lidar-only", "--data-root",
         str(synthetic_root), "--set", "data.options.frames=10", "--max-steps", "2",
         "--workers", "0", "--devices", "2", "--out", str(out), "--no-progress"],
        env={**os.environ, "OMP_NUM_THREADS": "1"}, text=True, capture_output=True,
        timeout=TIMEOUT,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr[-3000:]
    assert result.stdout.count("trained 2 steps") == 1  # rank 0 alone reports
    state = read_checkpoint(out / "checkpoints" / "last.pt")
    assert state["config"]["runtime"]["devices"] == 2 and state["step"] == 2
    evals = [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()
             if '"type": "eval"' in line]  # fmt: skip
    assert len(evals) == 1 and "map/3d/moderate" in evals[0]["metrics"]


_RESUMABLE_RUN = """
import sys
sys.path.insert(0, {tests!r})
import standin_detector
from cod_core.plugins import registry
registry().register(standin_detector, name="engine-standin-plugin")
from cod_core.engine import load_run_config, train
out, mode = sys.argv[1], sys.argv[2]
config = load_run_config("tiny", overrides=sys.argv[3:])
stop = 2 if mode == "first" else None
train(config, out_dir=out, progress=False, resume=mode == "resume", stop_at_step=stop)
"""


def _torchrun(out: Path, mode: str, overrides: list[str]) -> None:
    script = out.parent / "resumable_run.py"  # torchrun runs a file
    script.write_text(textwrap.dedent(_RESUMABLE_RUN).format(tests=str(Path(__file__).parent)))
    command = [sys.executable, "-m", "torch.distributed.run", "--standalone",
               "--nproc-per-node=2", str(script), str(out), mode, *overrides]  # fmt: skip
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    result = subprocess.run(command, env=env, text=True, capture_output=True, timeout=TIMEOUT)
    assert result.returncode == 0, result.stderr[-3000:]


@pytest.mark.slow
def test_a_resumed_two_process_run_reaches_the_uninterrupted_weights(synthetic_root, tmp_path):
    """Each rank resumes its own random states (``rng_ranks``): the fusion's training queries
    and RT-DETR's denoising queries draw from them, and with rank 0's states on every rank the
    resumed run trained other weights than the uninterrupted one."""
    overrides = ["model.kind=cod", "model.detector=engine-standin", f"data.root='{synthetic_root}'",
                 "data.options.frames=10", "optimization.batch_size=1", "optimization.max_steps=4",
                 "runtime.num_workers=0", "runtime.log_every=1", "eval.every_epochs=0",
                 "eval.precise_bn_frames=0"]  # fmt: skip
    whole, halves = tmp_path / "whole", tmp_path / "halves"
    _torchrun(whole, "full", overrides)
    _torchrun(halves, "first", overrides)
    stopped = read_checkpoint(halves / "checkpoints" / "last.pt")
    assert stopped["step"] == 2 and len(stopped["rng_ranks"]) == 2
    assert not torch.equal(stopped["rng_ranks"][0]["torch"], stopped["rng_ranks"][1]["torch"])
    _torchrun(halves, "resume", overrides)
    a = read_checkpoint(whole / "checkpoints" / "last.pt")
    b = read_checkpoint(halves / "checkpoints" / "last.pt")
    assert a["step"] == b["step"] == 4
    for name, value in a["model"].items():
        torch.testing.assert_close(b["model"][name], value, rtol=0, atol=0, msg=name)


_EMPTY_RANK_RUN = """
import datetime, sys
import torch.distributed as dist
sys.path.insert(0, {tests!r})
import empty_rank_detector
from cod_core.plugins import registry
registry().register(empty_rank_detector, name="engine-empty-rank-plugin")
from cod_core.engine import load_run_config, train
# a short collective timeout: a rank left waiting fails the test in a minute, not in 30
dist.init_process_group("gloo", timeout=datetime.timedelta(seconds=60))
config = load_run_config("tiny", overrides=sys.argv[2:])
train(config, out_dir=sys.argv[1], progress=False)
"""


@pytest.mark.parametrize(
    "name",
    ["pointpillars", "skipping", pytest.param("second", marks=pytest.mark.slow),
     pytest.param("pillarnet", marks=pytest.mark.slow),
     pytest.param("centerpoint", marks=pytest.mark.slow)],
)  # fmt: skip
def test_a_rank_whose_batches_have_no_points_trains_beside_the_others(
    name: str, synthetic_root, tmp_path
):
    """Rank 1's training batches have no point (``empty_rank_detector``): its sparse convs,
    pillar encoders and BatchNorms see empty inputs. Before, the built-in detectors skipped
    their BatchNorms and scatters then, rank 1 gave some parameters no gradient, and DDP
    (without unused-parameter search for a bare detector) paired rank 0's gradient reduction
    with rank 1's next collective: gloo aborted, NCCL would hang. Now every layer runs on an
    empty batch (SyncBatchNorm needs that too): the built-ins train here without DDP's search
    for unused parameters. That search is on for a plugin detector by default
    (``runtime.find_unused_parameters = "auto"``), so one that skips a layer on such a batch
    (``skipping``) trains as well."""
    search = "auto" if name == "skipping" else "off"  # the built-ins must not need the search
    overrides = ["model.kind=lidar", f"model.detector=empty-rank-{name}",
                 f"runtime.find_unused_parameters={search}",
                 f"data.root='{synthetic_root}'", "data.options.frames=10",
                 "optimization.batch_size=1", "optimization.max_steps=2",
                 "runtime.num_workers=0", "runtime.log_every=1", "eval.every_epochs=0",
                 "eval.precise_bn_frames=0"]  # fmt: skip
    out_dirs = [tmp_path / "rank0", tmp_path / "rank1"]
    script = textwrap.dedent(_EMPTY_RANK_RUN).format(tests=str(Path(__file__).parent))
    port = _free_port()
    processes = []
    for rank, out in enumerate(out_dirs):
        env = {**os.environ, "OMP_NUM_THREADS": "1", "WORLD_SIZE": "2", "RANK": str(rank),
               "LOCAL_RANK": str(rank), "MASTER_ADDR": "127.0.0.1", "MASTER_PORT": str(port)}  # fmt: skip
        processes.append(subprocess.Popen([sys.executable, "-c", script, str(out), *overrides],
                                          env=env, text=True, stderr=subprocess.PIPE))  # fmt: skip
    try:
        errors = [process.communicate(timeout=TIMEOUT)[1] for process in processes]
    finally:
        for process in processes:
            process.kill()
    failed = [f"rank {r}: {e[-2000:]}" for r, (p, e) in enumerate(zip(processes, errors))
              if p.returncode != 0]  # fmt: skip
    assert not failed, "\n".join(failed)
    state = read_checkpoint(out_dirs[0] / "checkpoints" / "last.pt")
    assert state["step"] == 2
    assert all(torch.isfinite(v).all() for v in state["model"].values() if v.is_floating_point())
