"""The train stages of several runs (``cod run --detector all``, ``--seeds N``) as one pool of jobs.

Run one after the other, four detectors' runs would each train the same separate RT-DETR (its
engine config does not depend on the 3D detector, unless a detector's recipe in
``plan.TINY_RECIPES`` or its length in ``plan.TINY_EPOCHS`` reaches it: then it is a training of
its own), and each run's second slot would idle once its short trainings are done. Pooled, every
distinct training runs once, longest first, on the two slots; a run whose training another run
already has takes a copy of that checkpoint (its folder stays complete on its own) and its report
says where it was trained.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from cod_core.benchmark.plan import Training
from cod_core.benchmark.processes import Job, run_jobs
from cod_core.benchmark.progress import JobProgress
from cod_core.benchmark.run_directory import atomic_write_json
from cod_core.benchmark.stages import BenchmarkRun, parallel_slots
from cod_core.errors import CodInputError

#: the order the pool starts jobs in: the longest kinds first (a COD step runs both branches)
_KIND_ORDER = {"cod": 0, "lidar": 1, "image": 2}


def training_key(run: BenchmarkRun, training: Training, data: dict[str, Any]) -> str:
    """What makes two trainings the same: the resolved engine config, without the 3D detector
    where the model has none (a bare RT-DETR ignores ``model.detector``)."""
    config = run.training_config(training, data)
    if config["model"]["kind"] == "image":
        config["model"]["detector"] = None
    return json.dumps(config, sort_keys=True, default=str)


def adopt_training(run: BenchmarkRun, training: Training, source: BenchmarkRun) -> None:
    """Give ``run`` a copy of ``source``'s finished ``training`` (the same engine config): the
    training's folder is emptied, the checkpoint copied, then the marker written, which names
    the folder the weights were trained in and the copy's SHA-256."""
    marker = source.dir.read_marker(f"train.{training.name}")
    source_checkpoint = source.checkpoint(training.name)
    if marker is None or not source_checkpoint.is_file():
        raise CodInputError(
            f"has no finished {training.name} training to share",
            path=source.training_dir(training.name),
        )
    folder = run.training_dir(training.name)
    if folder.exists():
        shutil.rmtree(folder)  # an unfinished training of its own must not sit beside the copy
    target = run.checkpoint(training.name)
    target.parent.mkdir(parents=True)
    partial = target.with_name(target.name + ".partial")
    shutil.copyfile(source_checkpoint, partial)
    os.replace(partial, target)
    atomic_write_json(
        run.dir.marker_path(f"train.{training.name}"),
        {
            **marker,
            "last_checkpoint": str(target),
            "best_checkpoint": None,
            # a copy of a copy still names where the weights were trained
            "trained_in": marker.get("trained_in", str(source.training_dir(training.name))),
            "checkpoint_sha256": _sha256(target),
        },
    )


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _sources(
    runs: Sequence[BenchmarkRun], keys: dict[tuple[Path, str], str]
) -> dict[str, BenchmarkRun]:
    """Per training key, the run that has (or will train) it: one whose training finished
    already, else the first in order. ``keys``: each (run folder, training name)'s key."""
    sources: dict[str, BenchmarkRun] = {}
    for run in runs:
        for training in run.plan.trainings:
            key = keys[run.root, training.name]
            done = run.dir.is_done(f"train.{training.name}")
            current = sources.get(key)
            if current is None or (done and not current.dir.is_done(f"train.{training.name}")):
                sources[key] = run
    return sources


def _training_keys(
    runs: Sequence[BenchmarkRun], data: dict[Path, dict[str, Any]]
) -> dict[tuple[Path, str], str]:
    """Every training's :func:`training_key`, resolved once."""
    return {
        (run.root, t.name): training_key(run, t, data[run.root])
        for run in runs
        for t in run.plan.trainings
    }


def run_labels(runs: Sequence[BenchmarkRun]) -> dict[Path, str]:
    """A name per run for its jobs and the report: the detector, or ``<detector>-seed<S>`` when
    several runs share a detector (``cod run --seeds N``)."""
    detectors = [run.plan.settings.detector for run in runs]
    if len(set(detectors)) == len(detectors):
        return {run.root: d for run, d in zip(runs, detectors)}
    return {run.root: f"{run.plan.settings.detector}-seed{run.plan.settings.seed}" for run in runs}


def train_side_by_side(runs: Sequence[BenchmarkRun]) -> None:
    """Prepare every run (folder, settings, data) and finish the train stage of each as one pool.

    A run whose train stage finished before is left as it is (and lends its trainings to the
    others); an interrupted pool continues where it stopped, as a single run's stage does.
    """
    data = {run.root: run.prepare() for run in runs}
    todo = [run for run in runs if not run.dir.is_done("train")]
    if not todo:
        return
    keys = _training_keys(runs, data)
    sources = _sources(runs, keys)
    labels = run_labels(runs)
    jobs: list[tuple[int, Job]] = []
    logs: dict[str, tuple[Path, int]] = {}
    adoptions: list[tuple[BenchmarkRun, Training, BenchmarkRun]] = []
    for run in todo:
        for training in run.unfinished_trainings():
            source = sources[keys[run.root, training.name]]
            if source is not run:
                adoptions.append((run, training, source))
                continue
            name = f"{labels[run.root]}.{training.name}"
            job, logs[name] = run.training_job(training, data[run.root], name=name)
            jobs.append((_KIND_ORDER.get(training.kind, 0), job))
    start = time.perf_counter()
    if jobs:
        ordered = [job for _, job in sorted(jobs, key=lambda item: item[0])]  # stable
        with JobProgress({job.name: logs[job.name] for job in ordered}) as progress:
            run_jobs(
                ordered,
                workdir=Path(os.path.commonpath([r.root.parent for r in todo])) / ".train-pool",
                parallel=parallel_slots(todo[0].plan),
                on_poll=progress.update,
            )
    for run, training, source in adoptions:
        adopt_training(run, training, source)
    seconds = time.perf_counter() - start
    pooled = [labels[run.root] for run in todo]
    for run in todo:
        run.dir.mark_done("train", seconds=seconds, outputs=run.train_outputs(), pooled_with=pooled)
        run.reported.add("train")  # its run() does not call it "done before" in this same call
        run.console.print(f"train: finished in {seconds:.1f} s (one pool: {', '.join(pooled)})")


__all__ = ["adopt_training", "run_labels", "train_side_by_side", "training_key"]
