"""CPU speed figures for RT-DETR (wired as ``cod bench rtdetr``).

- inference latency of R18 (80 classes, eval, no grad, batch 1) at 640×192 (KITTI aspect)
  and 640×640, unfused and with RepVGG blocks fused; median over several runs after warm-up;
- the ``tiny`` preset's training step (forward, loss, backward, AdamW step) on a batch of 8
  images of 128×384 with 1–4 random boxes each.

Timings depend on the machine and its load; each record states the thread count.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from typing import Any

import torch

from .build import build_criterion, build_rtdetr

__all__ = ["run_benchmark"]


def _median_ms(fn: Callable[[], Any], *, warmup: int, runs: int) -> tuple[float, list[float]]:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        fn()
        times.append((time.perf_counter() - start) * 1000.0)
    return statistics.median(times), times


def _random_targets(batch: int, generator: torch.Generator, num_classes: int) -> list[dict]:
    targets = []
    for _ in range(batch):
        n = int(torch.randint(1, 5, (1,), generator=generator))
        centres = torch.rand(n, 2, generator=generator) * 0.6 + 0.2
        sizes = torch.rand(n, 2, generator=generator) * 0.25 + 0.05
        labels = torch.randint(0, num_classes, (n,), generator=generator)
        targets.append({"boxes": torch.cat([centres, sizes], 1), "labels": labels})
    return targets


def _latency(variant: str, height: int, width: int, *, fused: bool, warmup: int, runs: int) -> dict:
    torch.manual_seed(0)
    model = build_rtdetr(variant, num_classes=80).eval()
    if fused:
        model.fuse_repvgg()
    images = torch.rand(1, 3, height, width)

    def forward() -> None:
        with torch.no_grad():
            model(images)

    median, times = _median_ms(forward, warmup=warmup, runs=runs)
    return {
        "name": f"{variant}{' fused' if fused else ''} inference {width}x{height}",
        "variant": variant,
        "mode": "eval, no grad" + (", RepVGG fused" if fused else ""),
        "input_wxh": f"{width}x{height}",
        "batch": 1,
        "median_ms": round(median, 1),
        "min_ms": round(min(times), 1),
        "runs": runs,
        "threads": torch.get_num_threads(),
    }


def _train_step(*, batch: int, warmup: int, runs: int) -> dict:
    torch.manual_seed(0)
    g = torch.Generator().manual_seed(0)
    model = build_rtdetr("tiny", num_classes=3).train()
    criterion = build_criterion("tiny", num_classes=3)
    optimizer = torch.optim.AdamW(model.parameters(), lr=1e-4)
    height, width = model.input_size
    images = torch.rand(batch, 3, height, width, generator=g)
    targets = _random_targets(batch, g, 3)

    def step() -> None:
        loss = sum(criterion(model(images, targets), targets).values())
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()

    median, times = _median_ms(step, warmup=warmup, runs=runs)
    return {
        "name": f"tiny train step {width}x{height}",
        "variant": "tiny",
        "mode": "train: forward + loss + backward + AdamW",
        "input_wxh": f"{width}x{height}",
        "batch": batch,
        "median_ms": round(median, 1),
        "min_ms": round(min(times), 1),
        "runs": runs,
        "threads": torch.get_num_threads(),
    }


def run_benchmark(
    *, quick: bool = False, progress: Callable[[int, int, str], None] | None = None
) -> list[dict]:
    """Run the figures listed in the module docstring; one dict per figure (median and min of
    the timed runs).

    ``quick`` uses fewer repetitions (1 warm-up, 3 runs) and skips the fused variants.
    ``progress(done, total, label)`` is called before each figure and once at the end.
    """
    warmup, runs = (1, 3) if quick else (2, 7)
    plan: list[tuple[str, Callable[[], dict]]] = []
    for height, width in ((192, 640), (640, 640)):
        for fused in (False,) if quick else (False, True):
            plan.append(
                (
                    f"r18{' fused' if fused else ''} {width}x{height}",
                    lambda h=height, w=width, f=fused: _latency(
                        "r18", h, w, fused=f, warmup=warmup, runs=runs
                    ),
                )
            )
    plan.append(("tiny train step", lambda: _train_step(batch=8, warmup=warmup, runs=runs)))
    records = []
    for done, (label, figure) in enumerate(plan):
        if progress is not None:
            progress(done, len(plan), label)
        records.append(figure())
    if progress is not None:
        progress(len(plan), len(plan), "done")
    return records
