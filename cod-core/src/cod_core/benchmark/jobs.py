"""The functions the child processes of ``cod run`` execute (importable under ``spawn``)."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from cod_core.benchmark.run_directory import atomic_write_json


def train_job(
    *, base: str, overrides: list[str], out_dir: str, resume: bool, done_file: str
) -> None:
    """Train one model with the engine; ``done_file`` records the result when it finished.

    A training the engine stopped early (Ctrl-C, SIGTERM) leaves its checkpoint for ``--resume``
    and no ``done_file``; the job then exits as interrupted.
    """
    from cod_core.engine import load_run_config, train

    # resolved here, by the engine code this process trains with
    config = load_run_config(base, overrides=overrides)
    start = time.perf_counter()
    devices = int(config["runtime"]["devices"])
    if devices > 1:
        steps = _train_distributed(
            config=config, out_dir=Path(out_dir), resume=resume, devices=devices
        )
        atomic_write_json(
            Path(done_file), {"seconds": round(time.perf_counter() - start, 3), "steps": steps}
        )
        return
    result = train(config, out_dir=Path(out_dir), resume=resume, progress=False)
    if result.interrupted:
        raise KeyboardInterrupt
    atomic_write_json(
        Path(done_file),
        {
            "seconds": round(time.perf_counter() - start, 3),
            "steps": result.steps,
            "last_checkpoint": str(result.last_checkpoint),
            "best_checkpoint": None
            if result.best_checkpoint is None
            else str(result.best_checkpoint),
        },
    )


def _train_distributed(*, config: dict[str, Any], out_dir: Path, resume: bool, devices: int) -> int:
    """``devices`` processes under torchrun (``python -m cod_core.engine.train``, the command
    ``cod train --devices N`` runs) on the resolved config; returns the steps trained."""
    from cod_core.benchmark.run_directory import atomic_write_text
    from cod_core.engine import dump_toml

    config_file = atomic_write_text(out_dir / "run_config.toml", dump_toml(config))
    command = [
        sys.executable, "-m", "torch.distributed.run", "--standalone",
        f"--nproc-per-node={devices}", "-m", "cod_core.engine.train", "--config", str(config_file),
        "--out", str(out_dir), "--no-progress", *(["--resume"] if resume else []),
    ]  # fmt: skip
    status = subprocess.call(command)
    if status == 130:
        raise KeyboardInterrupt
    if status != 0:
        raise RuntimeError(
            f"torchrun training exited with status {status} (log: {out_dir / 'log.jsonl'})"
        )
    from cod_core.benchmark.progress import last_step

    return last_step(out_dir / "log.jsonl")


def predict_jobs(*, predictions: list[dict[str, Any]]) -> None:
    """Predict the validation split once per entry (``cod_core.engine.predict`` keywords plus
    ``done_file``), in order; each finished prediction writes its ``done_file``."""
    from cod_core.benchmark.shared_head import is_shared_head, predict_matching_shared_head
    from cod_core.engine import predict

    for entry in predictions:
        entry = dict(entry)
        done_file = Path(entry.pop("done_file"))
        if done_file.is_file():
            continue
        if is_shared_head(entry):
            out = predict_matching_shared_head(
                checkpoint=Path(entry["checkpoint"]),
                cod_checkpoint=Path(entry["image_checkpoint"]),
                out_dir=Path(entry["out_dir"]),
                calib_noise=entry["calib_noise"],
                seed=entry["seed"],
                split=entry["split"],
            )
            atomic_write_json(done_file, {"out_dir": str(out)})
            continue
        entry["checkpoint"] = Path(entry["checkpoint"])
        entry["out_dir"] = Path(entry["out_dir"])
        if entry.get("image_checkpoint") is not None:
            entry["image_checkpoint"] = Path(entry["image_checkpoint"])
        out = predict(progress=False, **entry)
        atomic_write_json(done_file, {"out_dir": str(out)})
