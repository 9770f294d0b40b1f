"""``cod bench train``: frames/s of a training step per detector, and of the data loader beside it.

For each detector: the run config's model (``cod`` by default: the detector fused with RT-DETR)
takes ``steps`` timed training steps (forward, loss, backward, clipping, AdamW) on batches
collated beforehand, after ``warmup`` untimed ones; the loader's rate is that of the engine's
own DataLoader (``runtime.num_workers`` workers reading, cropping and collating the frames at
the model's input size) over the same frames. The loader must not be the bottleneck: its
rate should be at least 3x the step's. Timings depend on the machine and its load.
"""

from __future__ import annotations

import shutil
import statistics
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import click
import torch

__all__ = ["bench_train_command", "run_train_benchmark"]

Progress = Callable[[int, int, str], None]
BENCH_FRAMES = 16


def _loader_rate(frames, *, batch_size: int, input_size, workers: int, batches: int) -> float:
    from cod_core.engine.data import FrameOrder, frame_loader
    from cod_core.engine.data import batches as iterate

    order = FrameOrder(len(frames), shuffle=True, seed=0)
    loader = frame_loader(frames, batch_size=batch_size, input_size=input_size, order=order,
                          num_workers=workers)  # fmt: skip
    seen, start = 0, None
    for index, batch in enumerate(iterate(loader)):
        if index == 0:  # worker start-up is not the steady rate
            start = time.perf_counter()
            continue
        seen += len(batch)
        if index >= batches:
            break
    return seen / max(time.perf_counter() - start, 1e-9)


def _step_rate(config: dict, frames, *, steps: int, warmup: int) -> tuple[float, float]:
    from cod_core.engine.models import build_model, input_size
    from cod_core.engine.optim import build_optimizer
    from cod_core.structures import collate

    torch.manual_seed(0)
    model = build_model(config)
    optimizer = build_optimizer(model, config["optimization"])
    size, b = input_size(model), config["optimization"]["batch_size"]
    batches = [collate([frames[(i * b + j) % len(frames)] for j in range(b)], size)
               for i in range(warmup + steps)]  # fmt: skip
    times = []
    for index, batch in enumerate(batches):
        start = time.perf_counter()
        losses = model(batch).losses
        total = sum(losses.values())
        optimizer.zero_grad(set_to_none=True)
        total.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 10.0)
        optimizer.step()
        if index >= warmup:
            times.append(time.perf_counter() - start)
    median = statistics.median(times)
    return b / median, median * 1000.0


def run_train_benchmark(
    *,
    data_root: str | Path | None = None,
    detectors: Sequence[str] | None = None,
    kind: str = "cod",
    preset: str = "tiny",
    steps: int = 5,
    warmup: int = 2,
    frames: int = BENCH_FRAMES,
    progress: Progress | None = None,
) -> list[dict[str, Any]]:
    """One row per detector: ``step_fps`` (frames/s of a training step), ``step_ms`` (median),
    ``loader_fps`` (the DataLoader with the config's workers), ``ratio`` (loader / step)."""
    from cod_core.engine.config import load_run_config, override_text
    from cod_core.engine.data import build_dataset
    from cod_core.engine.models import build_model, input_size
    from cod_core.engine.threads import set_thread_pools
    from cod_core.plugins import list_detectors

    names = list(detectors) if detectors else [s.name for s in list_detectors()
                                               if s.name != "bev-cluster"]  # fmt: skip
    scratch = None
    if data_root is None:
        scratch = Path(tempfile.mkdtemp(prefix="cod-bench-train-"))
        data_root = scratch / "synthetic"
    rows = []
    try:
        for done, name in enumerate(names):
            if progress is not None:
                progress(done, len(names), f"{name} ({kind}, {preset})")
            settings = {"model.kind": kind, "model.detector": name, "data.root": str(data_root),
                        "data.options.frames": frames, "data.dataset": "synthetic"}  # fmt: skip
            config = load_run_config(preset, overrides=[override_text(k, v)
                                                        for k, v in settings.items()])  # fmt: skip
            set_thread_pools(config["runtime"]["threads"])
            dataset = build_dataset(config, "train", train=True)
            step_fps, step_ms = _step_rate(config, dataset, steps=steps, warmup=warmup)
            workers = config["runtime"]["num_workers"]
            size = input_size(build_model(config))
            loader_fps = _loader_rate(dataset, batch_size=config["optimization"]["batch_size"],
                                      input_size=size, workers=workers,
                                      batches=max(steps, 4))  # fmt: skip
            rows.append({"detector": name, "kind": kind, "preset": preset,
                         "batch": config["optimization"]["batch_size"], "step_ms": step_ms,
                         "step_fps": step_fps, "loader_fps": loader_fps,
                         "ratio": loader_fps / step_fps, "workers": workers,
                         "threads": torch.get_num_threads()})  # fmt: skip
        if progress is not None:
            progress(len(names), len(names), "done")
    finally:
        if scratch is not None:
            shutil.rmtree(scratch, ignore_errors=True)
    return rows


@click.command("train")
@click.option("--detector", "detectors", multiple=True, help="Detector(s) (default: all).")
@click.option("--kind", type=click.Choice(["cod", "lidar"]), default="cod", show_default=True)
@click.option("--preset", type=click.Choice(["tiny", "kitti"]), default="tiny", show_default=True)
@click.option("--data-root", type=click.Path(path_type=Path), default=None,
              help="Synthetic data folder (default: a temporary one).")  # fmt: skip
@click.option("--quick", is_flag=True, help="3 timed steps instead of 5.")
def bench_train_command(detectors, kind, preset, data_root, quick) -> None:
    """Frames/s of a training step per detector, and of the data loader beside it."""
    from cod_core.cli.bench import run_and_print
    from cod_core.cli.engine_errors import input_errors

    with input_errors():
        run_and_print(
            lambda progress: run_train_benchmark(data_root=data_root, detectors=detectors,
                                                 kind=kind, preset=preset,
                                                 steps=3 if quick else 5, progress=progress),
            title=f"training step vs data loader ({kind}, {preset}; frames/s)",
            columns=["detector", "batch", "step_ms", "step_fps", "loader_fps", "ratio",
                     "workers"],
        )  # fmt: skip
