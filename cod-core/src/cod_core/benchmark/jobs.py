"""The functions the child processes of ``cod run`` execute (importable under ``spawn``)."""

from __future__ import annotations

import json
import os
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
    # seconds of the interrupted sessions this training resumes (its folder is new otherwise)
    spent = Path(out_dir) / "interrupted_seconds.json"
    earlier = float(json.loads(spent.read_text())["seconds"]) if resume and spent.is_file() else 0.0
    start = time.perf_counter()
    devices = int(config["runtime"]["devices"])
    try:
        if devices > 1:
            steps = _train_distributed(
                config=config, out_dir=Path(out_dir), resume=resume, devices=devices
            )
            seconds = earlier + time.perf_counter() - start
            atomic_write_json(Path(done_file), {"seconds": round(seconds, 3), "steps": steps})
            return
        result = train(config, out_dir=Path(out_dir), resume=resume, progress=False)
        if result.interrupted:
            raise KeyboardInterrupt
    except KeyboardInterrupt:
        atomic_write_json(spent, {"seconds": round(earlier + time.perf_counter() - start, 3)})
        raise
    atomic_write_json(
        Path(done_file),
        {
            "seconds": round(earlier + time.perf_counter() - start, 3),
            "steps": result.steps,
            "last_checkpoint": str(result.last_checkpoint),
            "best_checkpoint": None
            if result.best_checkpoint is None
            else str(result.best_checkpoint),
        },
    )


def _diverged_message(log: Path) -> str | None:
    """The message of the training's ``diverged`` record, when its log has one."""
    if not log.is_file():
        return None
    for line in reversed(log.read_text(encoding="utf-8", errors="replace").splitlines()):
        if '"diverged"' in line:
            try:
                return str(json.loads(line)["message"])
            except (ValueError, KeyError, TypeError):
                return None
    return None


def _train_distributed(*, config: dict[str, Any], out_dir: Path, resume: bool, devices: int) -> int:
    """``devices`` processes under torchrun (``python -m cod_core.engine.train``, the command
    ``cod train --devices N`` runs) on the resolved config; returns the steps trained."""
    from cod_core.benchmark.run_directory import atomic_write_text
    from cod_core.engine import dump_toml

    config_file = atomic_write_text(out_dir / "run_config.toml", dump_toml(config))
    command = [
        sys.executable, "-m", "cod_core.engine.launch", "--standalone",
        f"--nproc-per-node={devices}", "-m", "cod_core.engine.train", "--config", str(config_file),
        "--out", str(out_dir), "--no-progress", *(["--resume"] if resume else []),
    ]  # fmt: skip
    from cod_core.benchmark.processes import run_forwarding_sigterm

    # a SIGTERM (cod run stopping) reaches torchrun, which stops its workers at a checkpoint
    status = run_forwarding_sigterm(command)
    if status == 130:
        raise KeyboardInterrupt
    if status != 0:
        reason = _diverged_message(out_dir / "log.jsonl")
        raise RuntimeError(
            f"torchrun training exited with status {status}"
            + (f": {reason}" if reason else f" (log: {out_dir / 'log.jsonl'})")
        )
    from cod_core.benchmark.progress import last_step

    return last_step(out_dir / "log.jsonl")


def claim(claims: Path, name: str) -> bool:
    """Whether this process is the first to claim ``name`` (an exclusively created file)."""
    claims.mkdir(parents=True, exist_ok=True)
    try:
        os.close(os.open(claims / f"{name}.claim", os.O_CREAT | os.O_EXCL | os.O_WRONLY))
    except FileExistsError:
        return False
    return True


def predict_jobs(
    *, groups: list[dict[str, Any]], claims: str, data_root: str | None = None
) -> None:
    """Predict the validation split, one pass per group that no other worker claimed first.

    A group (``BenchmarkRun.prediction_groups``) is one checkpoint under one noise setting with
    ``outputs``, each ``{"method", "out_dir", "done_file"}``; every finished prediction writes its
    ``done_file``. The separate RT-DETR's detections are shared between this worker's passes
    (:class:`~cod_core.engine.ImageDetectionCache`). ``data_root``: the frames to predict
    (default: each checkpoint config's root).
    """
    from cod_core.benchmark.shared_head import predict_matching_shared_head
    from cod_core.engine import ImageDetectionCache, predict_methods

    image_cache = ImageDetectionCache()
    for group in groups:
        outputs = [o for o in group["outputs"] if not Path(o["done_file"]).is_file()]
        if not outputs or not claim(Path(claims), group["name"]):
            continue
        if group["shared_image_head"]:
            (output,) = outputs
            predict_matching_shared_head(
                checkpoint=Path(group["checkpoint"]),
                cod_checkpoint=Path(group["image_checkpoint"]),
                out_dir=Path(output["out_dir"]),
                calib_noise=group["calib_noise"],
                seed=group["seed"],
                split=group["split"],
                data_root=data_root,
            )
        else:
            predict_methods(
                checkpoint=Path(group["checkpoint"]),
                out_dirs={o["method"]: Path(o["out_dir"]) for o in outputs},
                image_checkpoint=None
                if group["image_checkpoint"] is None
                else Path(group["image_checkpoint"]),
                calib_noise=group["calib_noise"],
                seed=group["seed"],
                split=group["split"],
                data_root=data_root,
                progress=False,
                image_cache=image_cache,
            )
        for output in outputs:
            atomic_write_json(Path(output["done_file"]), {"out_dir": output["out_dir"]})
