"""The functions the child processes of ``cod run`` execute (importable under ``spawn``)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from cod_core.benchmark.run_directory import atomic_write_json


def train_job(*, config: dict[str, Any], out_dir: str, resume: bool, done_file: str) -> None:
    """Train one model with the engine; ``done_file`` records the result when it finished.

    A training the engine stopped early (Ctrl-C, SIGTERM) leaves its checkpoint for ``--resume``
    and no ``done_file``; the job then exits as interrupted.
    """
    from cod_core.engine import train

    start = time.perf_counter()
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
