"""The training loop of a run config: :func:`train`.

Writes, under ``out_dir`` (rank 0 only): ``config.toml`` (the resolved config),
``checkpoints/last.pt`` (atomically, every ``runtime.checkpoint_every_epochs`` epochs, at the
end and on Ctrl-C / SIGTERM), ``checkpoints/best.pt`` (best ``eval.metric`` so far) and
``log.jsonl`` (every ``runtime.log_every`` steps, every evaluation). A checkpoint written at
the step of an evaluation also holds the evaluated weights (``inference``: the EMA when on,
with precise BatchNorm statistics when ``eval.precise_bn_frames`` > 0), which
:func:`~cod_core.engine.checkpoint.load_checkpoint` prefers, so predictions reproduce the
logged metrics. ``resume=True`` continues from ``checkpoints/last.pt`` and reaches the weights
of an uninterrupted run.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from copy import deepcopy as copy_module
from pathlib import Path
from typing import Any

import torch
from rich.console import Console
from torch import nn

from cod_core.engine.batchnorm import with_precise_batchnorm
from cod_core.engine.checkpoint import (
    RESUME_HINT,
    CheckpointError,
    capture_rng,
    check_identity,
    check_resumed_optimization,
    rank_rng,
    read_checkpoint,
    restore_rng,
    seed_everything,
    write_checkpoint,
)
from cod_core.engine.class_balance import frame_class_sets
from cod_core.engine.config import ConfigError
from cod_core.engine.data import FrameOrder, batches, build_dataset, frame_loader
from cod_core.engine.distributed import (
    DistContext,
    any_rank,
    gather_to_rank0,
    mean_over_ranks,
    setup_distributed,
    unused_parameter_search,
)
from cod_core.engine.divergence import DivergenceGuard
from cod_core.engine.ema import ModelEMA
from cod_core.engine.evaluation import (
    auto_metric,
    check_metric_name,
    evaluate_model,
    metric_value,
    not_held_out,
)
from cod_core.engine.mixed_precision_step import MixedPrecisionStep
from cod_core.engine.models import build_model, input_size, model_identity
from cod_core.engine.optim import (
    build_optimizer,
    build_scheduler,
    clip_gradients,
    schedule_end_note,
)
from cod_core.engine.progress import FrameRate, RunLog, progress_bar
from cod_core.engine.run_folder import (
    TrainResult,
    check_run_folder,
    holding_run,
    replacing_unfinished_run,
    write_run_config,
)
from cod_core.engine.signals import StopRequest
from cod_core.engine.threads import set_thread_pools
from cod_core.weights.init_specs import apply_run_init

__all__ = ["TrainResult", "seed_everything", "train"]


class _LossForward(nn.Module):
    """The model's total loss and its detached parts (what DDP wraps)."""

    def __init__(self, model: nn.Module) -> None:
        super().__init__()
        self.model = model

    def forward(self, batch: Any) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        losses = self.model(batch).losses
        if not losses:
            raise RuntimeError("the model returned no losses: do the training frames have labels?")
        total = sum(losses.values())
        return total, {k: v.detach() for k, v in losses.items()}


class _Run:
    """State of one training run (built by :func:`train`)."""

    def __init__(
        self, config: Mapping[str, Any], out_dir: Path, context: DistContext, *, resume: bool
    ) -> None:
        self.config = copy_module(dict(config))
        self.out_dir, self.context = out_dir, context
        opt, runtime = config["optimization"], config["runtime"]
        self.kind = config["model"]["kind"]
        self.class_names = tuple(config["model"]["class_names"])
        self.metric = config["eval"]["metric"]
        if self.metric == "auto":
            self.metric = auto_metric(self.kind)
        check_metric_name(self.metric, kind=self.kind, class_names=self.class_names)
        seed_everything(int(config["seed"]))
        model = build_model(config)  # first: a bad model config fails before any data work
        search = unused_parameter_search(runtime["find_unused_parameters"], model)  # checked too
        self.init_reports = [] if resume else apply_run_init(model, self.config)
        self.train_frames = self._dataset(config["data"]["train_split"], train=True)
        if runtime["sync_bn"] and context.distributed:
            if context.device.type != "cuda":
                raise ConfigError("runtime.sync_bn needs CUDA (torch's SyncBatchNorm is GPU-only)")
            model = nn.SyncBatchNorm.convert_sync_batchnorm(model)
        self.model = model.to(context.device)
        n = len(self.train_frames)
        balanced = frame_class_sets(self.train_frames) if config["data"]["class_balanced"] else None
        self.order = FrameOrder(n, shuffle=True, seed=int(config["seed"]), rank=context.rank,
                                world=context.world, drop_uneven=True,
                                frame_classes=balanced)  # fmt: skip
        self.order.set_epoch(0)
        self.batch_size = int(opt["batch_size"])
        self.steps_per_epoch = max(1, math.ceil(len(self.order) / self.batch_size))
        if opt["max_steps"] > 0:
            self.total_steps = int(opt["max_steps"])
        else:  # epochs of the plain order's steps: class-balanced epochs change no step count
            plain = FrameOrder(n, shuffle=False, seed=0, rank=context.rank, world=context.world,
                               drop_uneven=True)  # fmt: skip
            self.total_steps = int(opt["epochs"]) * max(1, math.ceil(len(plain) / self.batch_size))
        self.epochs = math.ceil(self.total_steps / self.steps_per_epoch)
        self.optimizer = build_optimizer(self.model, opt)
        self.scheduler = build_scheduler(self.optimizer, opt, total_steps=self.total_steps)
        self.ema = ModelEMA(self.model, decay=opt["ema_decay"]) if opt["ema"] else None
        self.precision = MixedPrecisionStep(device=context.device, enabled=bool(opt["amp"]))
        forward = _LossForward(self.model)
        if context.distributed:
            forward = nn.parallel.DistributedDataParallel(forward, find_unused_parameters=search)
        self.forward = forward
        self.epoch, self.epoch_step, self.step = 0, 0, 0
        self.best: dict[str, Any] | None = None
        self.checkpoints = out_dir / "checkpoints"
        self.log = RunLog(out_dir / "log.jsonl", enabled=context.is_main)
        self.guard = DivergenceGuard(log=self.log, checkpoints=self.checkpoints)
        self.history: list[dict[str, Any]] = []
        data = config["data"]  # the val split read now: a bad name fails before training
        self._val_frames = self._dataset(data["val_split"], train=False)
        if data["val_split"] != data["train_split"]:  # the same split twice is a choice
            self.warn(not_held_out(self.train_frames, self._val_frames))  # (cod run's)
        #: (step, weights) of the last evaluated model (EMA and precise BN applied)
        self.inference: tuple[int, dict[str, torch.Tensor] | None] = (-1, None)

    def _dataset(self, split: str, *, train: bool):
        """The split's dataset; rank 0 first (a synthetic set is generated on first use)."""
        if self.context.is_main:
            frames = build_dataset(self.config, split, train=train)
        self.context.barrier()
        if not self.context.is_main:
            frames = build_dataset(self.config, split, train=train)
        return frames

    # ------------------------------------------------------------------ checkpoints
    def rng_states(self) -> list[dict[str, Any]] | None:
        """Every rank's random states on rank 0 (rank order), None on the others; every rank
        must call it (a collective when distributed)."""
        return gather_to_rank0(self.context, [capture_rng(self.context.device)])

    def state(self, rng: list[dict[str, Any]]) -> dict[str, Any]:
        """The checkpoint; ``rng`` from :meth:`rng_states` (each rank resumes its own)."""
        return {
            "config": dict(self.config),
            "identity": model_identity(self.config),
            "model": self.model.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "scheduler": self.scheduler.state_dict(),
            "ema": None if self.ema is None else self.ema.state_dict(),
            "scaler": self.precision.state_dict(),
            "rng": rng[0],  # rank 0's (a single process: its only one)
            "rng_ranks": rng,
            "epoch": self.epoch,
            "epoch_step": self.epoch_step,
            "step": self.step,
            "best": self.best,
            "inference": self.inference[1] if self.inference[0] == self.step else None,
            "metrics": self.history[-1]["metrics"] if self.history else None,
        }

    def save(self) -> None:
        self.check_weights()
        rng = self.rng_states()
        if self.context.is_main:
            write_checkpoint(self.checkpoints / "last.pt", self.state(rng))
        self.context.barrier()

    def resume(self) -> None:
        path = self.checkpoints / "last.pt"
        state = read_checkpoint(path)
        check_identity(state, model_identity(self.config), path=path, hint=RESUME_HINT)
        opt = self.config["optimization"]
        check_resumed_optimization(state, opt, path=path, total_steps=self.total_steps)
        try:
            self.model.load_state_dict(state["model"])
            self.optimizer.load_state_dict(state["optimizer"])
        except (RuntimeError, ValueError) as err:
            line = str(err).strip().splitlines()[0]
            raise CheckpointError(f"does not fit this run: {line[:160]}", path=path) from None
        self.scheduler.load_state_dict(state["scheduler"])
        self.warn(schedule_end_note(self.scheduler, self.total_steps, step=state["step"]))
        if self.ema is not None and state.get("ema"):
            self.ema.load_state_dict(state["ema"])
        self.precision.load_state_dict(state.get("scaler"))
        self.epoch, self.epoch_step, self.step = state["epoch"], state["epoch_step"], state["step"]
        self.best = state.get("best")
        if self.step < self.total_steps:  # a checkpoint of before, whose max_steps end closed
            self.epochs = max(self.epochs, self.epoch + 1)  # its epoch: more steps go on
        restore_rng(rank_rng(state, rank=self.context.rank, world=self.context.world),
                    self.context.device)  # fmt: skip

    # ------------------------------------------------------------------ evaluation
    def warn(self, message: str | None) -> None:
        """A warning line on the terminal (rank 0) and in the run log; none for None."""
        if message and self.context.is_main:
            Console(stderr=True).print(f"Warning: {message}", highlight=False, soft_wrap=True)
            self.log.write({"type": "warning", "step": self.step, "message": message})

    def check_weights(self) -> None:
        models = [self.model] + ([] if self.ema is None else [self.ema.module])
        self.guard.weights(models, step=self.step, epoch=self.epoch)

    def evaluate(self) -> None:
        self.check_weights()
        model = self.ema.module if self.ema is not None else self.model
        with torch.random.fork_rng(devices=[]):
            model = with_precise_batchnorm(model, self.train_frames, batch_size=self.batch_size,
                                           count=self.config["eval"]["precise_bn_frames"],
                                           num_workers=self.config["runtime"]["num_workers"],
                                           device=self.context.device)  # fmt: skip
            metrics = evaluate_model(
                model,
                self._val_frames,
                kind=self.kind,
                class_names=self.class_names,
                context=self.context,
                batch_size=self.batch_size,
                num_workers=self.config["runtime"]["num_workers"],
                max_frames=self.config["eval"]["max_frames"],
            )
        self.model.train()
        self.inference = (self.step, {k: v.detach().clone() for k, v in model.state_dict().items()})
        metrics = self.context.broadcast(metrics)
        record = {"type": "eval", "epoch": self.epoch, "step": self.step, "metrics": metrics}
        self.history.append(record)
        self.log.write(record)
        value = metric_value(metrics, self.metric) if metrics else float("nan")
        # a collective, so on every rank whatever the comparison below decides
        rng = self.rng_states() if metrics else None
        if metrics and (self.best is None or value > self.best["value"]):
            self.best = {"metric": self.metric, "value": value, "step": self.step}
            if self.context.is_main:
                write_checkpoint(self.checkpoints / "best.pt", self.state(rng))

    # ------------------------------------------------------------------ one step
    def train_step(self, batch: Any) -> tuple[float, dict[str, float]]:
        batch = batch.to(self.context.device)
        batch.needs_detections = False  # a step reads the losses only (models may skip decoding)
        with self.precision.autocast(), self.guard.outputs(step=self.step + 1, epoch=self.epoch):
            total, parts = self.forward(batch)
        self.optimizer.zero_grad(set_to_none=True)
        self.precision.backward(total)
        value, values = float(total.detach()), {k: float(v) for k, v in parts.items()}
        self.guard.loss(value, values, step=self.step + 1, epoch=self.epoch,  # before the step
                        anywhere=any_rank(self.context, not math.isfinite(value)))  # fmt: skip
        clip = self.config["optimization"]["grad_clip"]
        if clip > 0:
            self.precision.unscale_(self.optimizer)
            clip_gradients(self.model, clip)
        self.precision.step(self.optimizer)
        self.scheduler.step()
        if self.ema is not None:
            self.ema.update(self.model)
        self.step += 1
        self.epoch_step += 1
        return value, values


def _due(every: int, epoch_done: int, last: bool) -> bool:
    return last or (every > 0 and epoch_done % every == 0)


def train(
    config: Mapping[str, Any],
    *,
    out_dir: str | Path,
    resume: bool = False,
    progress: bool = True,
    stop_at_step: int | None = None,
) -> TrainResult:
    """Train the model of ``config`` (see :func:`~cod_core.engine.config.load_run_config`).

    ``stop_at_step`` stops as Ctrl-C would (checkpoint, ``interrupted=True``) once that many
    steps are done (time-boxed runs, tests). Under torchrun every rank calls this; rank 0 alone
    writes files.

    Raises:
        CodInputError (ConfigError, CheckpointError, FrameLoadError): one-line input errors;
            also ``out_dir`` holding a run already when not ``resume``.
    """
    out_dir = Path(out_dir)
    check_run_folder(out_dir, resume=resume)
    with holding_run(out_dir):  # one training per run folder at a time
        return _train(config, out_dir, resume=resume, progress=progress, stop_at_step=stop_at_step)


def _train(
    config: Mapping[str, Any], out_dir: Path, *, resume: bool, progress: bool,
    stop_at_step: int | None,
) -> TrainResult:  # fmt: skip
    runtime = config["runtime"]
    set_thread_pools(runtime["threads"])
    context = setup_distributed(runtime["device"])
    with replacing_unfinished_run(out_dir, enabled=not resume and context.is_main):
        run = _Run(config, out_dir, context, resume=resume)
    config = run.config  # with the options upstream weights need
    if resume:
        run.resume()
    if context.is_main:
        write_run_config(out_dir, config)
    for report in run.init_reports:
        run.log.write({"type": "init", "target": report.target, "path": report.path,
                       "complete": report.complete, "summary": report.summary()})  # fmt: skip
        if context.is_main:  # also without a progress bar: what was loaded is no detail
            Console(stderr=True).print(report.summary(), highlight=False, soft_wrap=True)
    stop = StopRequest()
    interrupted = False
    log_every = runtime["log_every"]
    with stop.installed(), progress_bar(progress and context.is_main) as bar:
        task = bar.add_task("train", total=run.total_steps, completed=run.step, info="")
        while run.epoch < run.epochs and run.step < run.total_steps and not interrupted:
            run.order.set_epoch(run.epoch, skip=run.epoch_step * run.batch_size)
            if hasattr(run.train_frames, "set_epoch"):
                run.train_frames.set_epoch(run.epoch)
            loader = frame_loader(
                run.train_frames,
                batch_size=run.batch_size,
                input_size=input_size(run.model),
                order=run.order,
                num_workers=runtime["num_workers"],
                seed=int(config["seed"]) + run.epoch,
            )
            run.model.train()
            midway = False
            rate = FrameRate(step=run.step, frames_per_step=run.batch_size * context.world)
            for batch in stop.guard(batches(loader)):
                loss, parts = run.train_step(batch)
                if run.step % log_every == 0 or run.step == run.total_steps:
                    mean = mean_over_ranks(context, {**parts, "__total__": loss})
                    loss = mean.pop("__total__")
                    parts = {k: mean[k] for k in parts}
                    fps = rate.read(run.step)
                    lr = run.optimizer.param_groups[0]["lr"]
                    run.log.write({"type": "train", "epoch": run.epoch, "step": run.step,
                                   "loss": loss, "losses": parts, "lr": lr,
                                   "frames_per_s": fps})  # fmt: skip
                    shown = " ".join(f"{k}={v:.3f}" for k, v in parts.items())
                    bar.update(task, info=f"loss={loss:.3f} {shown} {fps:.1f} fr/s")
                bar.update(task, completed=run.step)
                wanted = stop.requested is not None or run.step == stop_at_step
                if any_rank(context, wanted):
                    interrupted = True
                    break
                if run.step >= run.total_steps:
                    midway = run.epoch_step < run.steps_per_epoch
                    break
            if not interrupted and any_rank(context, stop.requested is not None):
                interrupted = True  # the loader ended because of the signal
            if interrupted:
                run.log.write({"type": "stopped", "step": run.step,
                               "reason": stop.requested or "stop_at_step"})  # fmt: skip
                run.save()
                break
            if not midway:  # an epoch that max_steps ended midway stays open for a resume
                run.epoch, run.epoch_step = run.epoch + 1, 0  # with more steps
            last = run.epoch >= run.epochs or run.step >= run.total_steps
            if _due(config["eval"]["every_epochs"], run.epoch, last):
                run.evaluate()
            if _due(runtime["checkpoint_every_epochs"], run.epoch, last):
                run.save()
    best = out_dir / "checkpoints" / "best.pt"
    return TrainResult(
        last_checkpoint=out_dir / "checkpoints" / "last.pt",
        best_checkpoint=best if best.is_file() else None,
        history=run.history,
        steps=run.step,
        interrupted=interrupted,
        init_summaries=[r.summary() for r in run.init_reports],
    )
