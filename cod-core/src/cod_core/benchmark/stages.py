"""The stages of ``cod run`` over one run directory: data → train → predict → evaluate → report.

A stage that finished (its marker exists, :class:`RunDirectory`) is skipped; inside the train
and predict stages every model and every prediction has its own marker too, so an interrupted
stage redoes only what did not finish. Trainings and predictions run in child processes, two
side by side on a two-core CPU, one thread each.
"""

from __future__ import annotations

import json
import shutil
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from rich.console import Console

from cod_core.benchmark import configs
from cod_core.benchmark.plan import CLASS_NAMES, RunPlan, Training
from cod_core.benchmark.processes import Job, run_jobs
from cod_core.benchmark.progress import JobProgress, frame_progress
from cod_core.benchmark.run_data import prepare_run_data
from cod_core.benchmark.run_directory import RunDirectory, atomic_write_json
from cod_core.benchmark.run_record import SettingsMismatchError, check_run_record

Log = Callable[[str], None]


def parallel_slots(plan: RunPlan) -> int:
    """Child processes side by side: two on a CPU (one per core); one on a GPU, or when each
    training is itself ``--devices N`` processes."""
    import torch

    return 1 if torch.cuda.is_available() or plan.settings.devices > 1 else 2


class BenchmarkRun:
    """One detector's run in ``root``.

    Args:
        plan: what to do (:func:`cod_core.benchmark.plan.make_plan`).
        root: the run directory (``--out``).
        resume: continue an interrupted training from its last checkpoint.
        console: where progress and messages go.
    """

    def __init__(
        self, *, plan: RunPlan, root: Path, resume: bool = False, console: Console | None = None
    ) -> None:
        self.plan = plan
        self.dir = RunDirectory(root=root)
        self.resume = resume
        self.console = console or Console(stderr=True)
        #: stages already announced in this process (finished here, or found finished)
        self.reported: set[str] = set()

    # ------------------------------------------------------------------ bookkeeping
    @property
    def root(self) -> Path:
        return self.dir.root

    def check_settings(self) -> None:
        """Record the plan in ``run.json``, or refuse a directory made with another plan."""
        check_run_record(self.root / "run.json", self.plan)

    def _stage(self, name: str, body: Callable[[], dict[str, Any]]) -> dict[str, Any]:
        marker = self.dir.read_marker(name)
        if marker is not None:
            if name not in self.reported:
                self.console.print(
                    f"[dim]{name}: done before ({marker['seconds']:.0f} s), skipped[/dim]"
                )
                self.reported.add(name)
            return marker["outputs"]
        self.console.print(f"[bold]{name}[/bold] …")
        start, earlier = time.perf_counter(), self.dir.earlier_seconds(name)
        try:
            outputs = body()
        except BaseException:  # Ctrl-C, a failed job: the next session adds its own time
            self.dir.add_earlier_seconds(name, time.perf_counter() - start)
            raise
        seconds = time.perf_counter() - start
        self.dir.mark_done(name, seconds=earlier + seconds, outputs=outputs)
        self.reported.add(name)
        before = f" (and {earlier:.1f} s in interrupted sessions)" if earlier else ""
        self.console.print(f"{name}: finished in {seconds:.1f} s{before}")
        return outputs

    def prepare(self) -> dict[str, Any]:
        """The run folder, its recorded settings and the data stage; returns the data outputs."""
        self.root.mkdir(parents=True, exist_ok=True)
        self.check_settings()
        return self._stage("data", self.stage_data)

    def run(self) -> dict[str, Any]:
        """Every stage in order; returns the report stage's outputs (paths)."""
        data = self.prepare()
        self._stage("train", lambda: self.stage_train(data))
        self._stage("predict", lambda: self.stage_predict(data))
        self._stage("evaluate", lambda: self.stage_evaluate(data))
        recorded = self._stage("report", lambda: self.stage_report(data))
        return self.dir.report_artefacts(
            plots=recorded.get("precision-recall plots", []), gallery=recorded.get("gallery", [])
        )

    # ------------------------------------------------------------------ data
    def stage_data(self) -> dict[str, Any]:
        return prepare_run_data(self.plan, console=self.console)

    # ------------------------------------------------------------------ train
    def training_dir(self, name: str) -> Path:
        return self.root / "train" / name

    def training_config(self, training: Training, data: dict[str, Any]) -> dict[str, Any]:
        """The engine config of one training."""
        return configs.training_config(plan=self.plan, training=training, data=data)

    def unfinished_trainings(self) -> list[Training]:
        return [t for t in self.plan.trainings if not self.dir.is_done(f"train.{t.name}")]

    def training_job(
        self, training: Training, data: dict[str, Any], *, name: str | None = None
    ) -> tuple[Job, tuple[Path, int]]:
        """One unfinished training as a child-process job (named ``name``, default the
        training's), and what its progress bar follows: (its ``log.jsonl``, its steps)."""
        marker = f"train.{training.name}"
        out_dir = self.training_dir(training.name)
        self.training_config(training, data)  # a bad config fails here, in one line
        unfinished = (out_dir / "checkpoints" / "last.pt").is_file()
        if unfinished and not self.resume:
            self.console.print(
                f"[yellow]{training.name}: an unfinished training is in {out_dir}; starting it "
                "again (pass --resume to continue it)[/yellow]"
            )
            # the run's own folder: before, the engine refused it ("already holds a run")
            shutil.rmtree(out_dir)
        elif unfinished:
            self.console.print(f"{training.name}: continuing the interrupted training")
        job = Job(
            name=name or training.name,
            function="cod_core.benchmark.jobs:train_job",
            kwargs={
                "base": configs.config_base(self.plan),
                "overrides": configs.training_overrides(
                    plan=self.plan, training=training, data=data
                ),
                "out_dir": str(out_dir),
                "resume": self.resume and unfinished,
                "done_file": str(self.dir.marker_path(marker)),
            },
        )
        return job, (out_dir / "log.jsonl", training.steps)

    def train_outputs(self) -> dict[str, Any]:
        """Each training's checkpoint, seconds and steps (from its marker)."""
        outputs = {}
        for training in self.plan.trainings:
            marker = self.dir.read_marker(f"train.{training.name}") or {}
            outputs[training.name] = {
                "checkpoint": marker.get("last_checkpoint"),
                "seconds": marker.get("seconds"),
                "steps": marker.get("steps"),
                **({"trained_in": marker["trained_in"]} if "trained_in" in marker else {}),
            }
        return outputs

    def stage_train(self, data: dict[str, Any]) -> dict[str, Any]:
        jobs, progress_logs = [], {}
        for training in self.unfinished_trainings():
            job, progress_logs[training.name] = self.training_job(training, data)
            jobs.append(job)
        if jobs:
            with JobProgress(progress_logs) as progress:
                run_jobs(
                    jobs,
                    workdir=self.root / "train",
                    parallel=parallel_slots(self.plan),
                    on_poll=progress.update,
                )
        return self.train_outputs()

    # ------------------------------------------------------------------ predict
    def checkpoint(self, name: str) -> Path:
        return self.training_dir(name) / "checkpoints" / "last.pt"

    def prediction_dir(self, name: str) -> Path:
        return self.root / "predict" / name

    def prediction_groups(self) -> list[dict[str, Any]]:
        """The unfinished predictions as passes over the validation frames.

        Predictions of one checkpoint under one noise setting share a pass
        (:func:`cod_core.engine.predict_methods`): ``projection`` and ``matching`` of the
        detector alone, ``cod`` and its 3D branch alone (``cod3d``). ``matching`` through COD's
        own image head (``--shared-image-head``) is a pass of its own.
        """
        groups: list[dict[str, Any]] = []
        for p in self.plan.predictions:
            done = self.dir.marker_path(f"predict.{p.name}")
            if done.is_file():
                continue
            output = {"method": p.method, "out_dir": str(self.prediction_dir(p.name)),
                      "done_file": str(done)}  # fmt: skip
            shared_head = (
                p.image_model is not None and self.plan.training(p.image_model).kind == "cod"
            )
            image = None if p.image_model is None else str(self.checkpoint(p.image_model))
            for group in groups:
                methods = {o["method"] for o in group["outputs"]}
                if (
                    not shared_head
                    and not group["shared_image_head"]
                    and group["checkpoint"] == str(self.checkpoint(p.model))
                    and group["calib_noise"] == p.noise
                    and p.method not in methods
                    and not {"cod", "matching"} <= methods | {p.method}
                    and (image is None or group["image_checkpoint"] in (None, image))
                ):
                    group["outputs"].append(output)
                    group["image_checkpoint"] = group["image_checkpoint"] or image
                    break
            else:
                groups.append({
                    "name": p.name,
                    "checkpoint": str(self.checkpoint(p.model)),
                    "image_checkpoint": image,
                    "shared_image_head": shared_head,
                    "calib_noise": p.noise,
                    "seed": self.plan.settings.seed,
                    "split": "val",
                    "outputs": [output],
                })  # fmt: skip
        return groups

    def stage_predict(self, data: dict[str, Any]) -> dict[str, Any]:
        groups = self.prediction_groups()
        done_files = [Path(o["done_file"]) for g in groups for o in g["outputs"]]
        slots = min(parallel_slots(self.plan), len(groups))
        if groups:
            # the workers take the passes in order, each the next one nobody has claimed
            claims = self.root / "predict" / ".claims"
            if claims.is_dir():
                for stale in claims.iterdir():
                    stale.unlink()
            with JobProgress.counting(len(done_files), done_files) as progress:
                run_jobs(
                    [
                        Job(
                            name=f"predict{i}",
                            function="cod_core.benchmark.jobs:predict_jobs",
                            # the frames of this run's data stage (what evaluate scores
                            # against), not the root a checkpoint's config remembers
                            kwargs={
                                "groups": groups,
                                "claims": str(claims),
                                "data_root": str(data["root"]),
                            },
                        )
                        for i in range(slots)
                    ],
                    workdir=self.root / "predict",
                    parallel=slots,
                    on_poll=progress.update,
                )
        return {p.name: str(self.prediction_dir(p.name)) for p in self.plan.predictions}

    # ------------------------------------------------------------------ evaluate
    def stage_evaluate(self, data: dict[str, Any]) -> dict[str, Any]:
        from cod_core.benchmark.plots import write_pr_plots
        from cod_core.benchmark.scoring import ground_truth_location, score_prediction

        scores = {}
        with frame_progress("evaluate", len(self.plan.predictions)) as update:
            for i, p in enumerate(self.plan.predictions):
                pred_dir = self.prediction_dir(p.name)
                gt_dir, split_file = ground_truth_location(pred_dir, Path(data["root"]), "val")
                scores[p.name] = score_prediction(
                    prediction_dir=pred_dir, gt_dir=gt_dir, split_file=split_file
                )
                atomic_write_json(self.root / "eval" / f"{p.name}.json", scores[p.name].to_dict())
                update(i + 1, len(self.plan.predictions))
        ceilings = self.stage_ceilings(data)
        bbox_methods = [("projection", "projection"), ("matching", "matching")]
        if self.plan.settings.ablation:
            bbox_methods.append(("cod_clean", "COD (no noise training)"))
        bbox_methods.append(("cod", "COD"))
        plots = write_pr_plots(
            scores,
            self.root / "plots",
            bbox_methods=bbox_methods,
            ap3d_methods=[("projection", f"{self.plan.settings.detector} alone"), ("cod", "COD")],
        )
        if not plots:
            self.console.print(
                "[yellow]no precision-recall plots: pip install 'cod-eval[plot]'[/yellow]"
            )
        return {
            "scores": {
                p.name: str(self.root / "eval" / f"{p.name}.json") for p in self.plan.predictions
            },
            "plots": [str(p) for p in plots],
            "projection_ceiling": str(ceilings),
        }

    def stage_ceilings(self, data: dict[str, Any]) -> Path:
        """``eval/projection_ceiling.json``: ground-truth 3D boxes projected through each noise
        setting's calibration (:mod:`cod_core.benchmark.ceiling`), seeded as the predictions."""
        from cod_core.benchmark.ceiling import projection_ceilings
        from cod_core.benchmark.plan import NOISE_SETTINGS

        path = self.root / "eval" / "projection_ceiling.json"
        ceilings = projection_ceilings(
            dataset=data["dataset"],
            root=data["root"],
            split="val",
            noises=NOISE_SETTINGS,
            seed=self.plan.settings.seed,
        )
        atomic_write_json(path, ceilings)
        return path

    def load_ceilings(self) -> dict[str, Any] | None:
        """The projection ceilings of the evaluate stage (None for a run evaluated before they
        existed)."""
        path = self.root / "eval" / "projection_ceiling.json"
        if not path.is_file():
            return None
        return json.loads(path.read_text(encoding="utf-8"))

    def load_scores(self) -> dict[str, dict[str, Any]]:
        return {
            p.name: json.loads((self.root / "eval" / f"{p.name}.json").read_text(encoding="utf-8"))
            for p in self.plan.predictions
        }

    # ------------------------------------------------------------------ report
    def stage_report(self, data: dict[str, Any]) -> dict[str, Any]:
        from cod_core.benchmark.branch_weights import branch_weight_table
        from cod_core.benchmark.claims import run_verdicts
        from cod_core.benchmark.gallery_stage import write_run_gallery
        from cod_core.benchmark.report import write_reports
        from cod_core.benchmark.tables import run_tables

        scores = self.load_scores()
        ceilings = self.load_ceilings()
        tables = run_tables(self.plan, scores, ceilings=ceilings)
        branch = branch_weight_table(self.plan, self.checkpoint,
                                     deterministic=parallel_slots(self.plan) == 2)  # fmt: skip
        if branch is not None:
            tables = [*tables, branch]
        verdicts = run_verdicts(self.plan, scores, ceilings=ceilings)
        gallery = write_run_gallery(self, data)
        evaluate = self.dir.read_marker("evaluate") or {}
        outputs = self.dir.report_artefacts(plots=evaluate.get("outputs", {}).get("plots", []),
                                            gallery=[str(p) for p in gallery])  # fmt: skip
        artefacts = {k: v for k, v in outputs.items() if k not in ("report_md", "report_json")}
        timings = self.dir.stage_seconds()
        trainings = self.train_outputs()
        md, js = write_reports(
            self.root,
            plan=self.plan,
            tables=tables,
            verdicts=verdicts,
            scores=scores,
            timings=timings,
            training_timings={
                n: t["seconds"] for n, t in trainings.items() if t["seconds"] is not None
            },
            data=data,
            artefacts=artefacts,
            trained_in={n: t["trained_in"] for n, t in trainings.items() if "trained_in" in t},
            pooled_with=(self.dir.read_marker("train") or {}).get("pooled_with", []),
        )
        return {"report_md": str(md), "report_json": str(js), **artefacts}


__all__ = ["CLASS_NAMES", "BenchmarkRun", "SettingsMismatchError"]
