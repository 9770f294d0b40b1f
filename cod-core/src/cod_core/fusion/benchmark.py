"""CPU speed of COD (wired as ``cod bench cod``): the consistency detector's forward against the
same 3D detector and RT-DETR run separately on the same inputs.

For each preset: a batch of toy frames with 1242×375 images (KITTI's size) and a few objects,
collated to the preset's input size; eval mode, no grad. ``cod`` times
``ConsistencyDetector.forward`` (detector → LiDAR queries → RT-DETR encode/decode with the extra
queries → consistent detections); ``separate`` times the model's own 3D detector forward plus
its RT-DETR forward without extra queries plus RT-DETR's post-processing. The two are timed
alternately, in ABBA order (so machine load and caches favour neither); each figure is the
median of the runs, and the overhead is ``cod / separate - 1`` of the medians. An untrained detector finds nothing, which would hide
the queries' cost: its forward runs as usual but its detections are replaced by the frames'
ground-truth boxes (score 0.9), 5–8 per frame, in both timings; the number of LiDAR queries
per sample is reported.
"""

from __future__ import annotations

import dataclasses
import statistics
import time
from collections.abc import Callable

import torch
from torch import nn

from cod_core.detector import Detector3DOutput
from cod_core.fusion.builder import build_consistency_detector
from cod_core.structures import Batch, Detections3D, collate

__all__ = ["run_benchmark"]

CLASSES = ("Car", "Pedestrian", "Cyclist")


class _GroundTruthDetections(nn.Module):
    """Runs ``detector`` and answers with ``detections`` (what a trained detector would find)."""

    def __init__(self, detector: nn.Module, detections: list[Detections3D]) -> None:
        super().__init__()
        self.detector = detector
        self.class_names = detector.class_names
        self.detections = detections

    def forward(self, batch: Batch) -> Detector3DOutput:
        out = self.detector(batch)
        return Detector3DOutput(losses=out.losses, detections=list(self.detections))


def _figure(*, detector: str, preset: str, batch_size: int, warmup: int, runs: int) -> dict:
    from cod_core.toy_data import toy_frames

    torch.manual_seed(0)
    model = build_consistency_detector(detector=detector, preset=preset, class_names=CLASSES)
    model.eval()
    frames = toy_frames(batch_size, seed=0, with_images=True, objects_per_frame=(5, 8))
    batch = collate(frames, model.input_size)
    truth = [
        Detections3D(
            boxes=t.boxes3d.clone(),
            scores=torch.full((len(t.labels),), 0.9),
            labels=t.labels.clamp(min=0),
        )
        for t in batch.targets
    ]
    model.detector3d = _GroundTruthDetections(model.detector3d, truth)
    batch = dataclasses.replace(batch, targets=None)

    def cod() -> None:
        with torch.no_grad():
            model(batch)

    def separate() -> None:
        with torch.no_grad():
            model.detector3d(batch)
            model.postprocessor(model.image_head(batch.images))

    for _ in range(warmup):
        cod()
        separate()
    cod_ms, separate_ms = [], []
    for run in range(runs):
        pair = [(cod, cod_ms), (separate, separate_ms)]
        for fn, times in pair if run % 2 == 0 else pair[::-1]:  # ABBA: no order bias
            start = time.perf_counter()
            fn()
            times.append((time.perf_counter() - start) * 1000.0)
    with torch.no_grad():
        queries = model(batch).queries
    per_sample = queries.valid.sum(dim=1).tolist() if queries is not None else []
    cod_median, separate_median = statistics.median(cod_ms), statistics.median(separate_ms)
    height, width = model.input_size
    return {
        "name": f"{model.name} {preset} {width}x{height}",
        "preset": preset,
        "batch": batch_size,
        "queries": "/".join(str(int(q)) for q in per_sample),
        "cod_ms": round(cod_median, 1),
        "separate_ms": round(separate_median, 1),
        "overhead_%": round(100.0 * (cod_median / separate_median - 1.0), 1),
        "runs": runs,
        "threads": torch.get_num_threads(),
    }


def run_benchmark(
    *,
    detector: str = "pointpillars",
    presets: tuple[str, ...] = ("tiny", "kitti"),
    batch_size: int = 1,
    quick: bool = False,
    progress: Callable[[int, int, str], None] | None = None,
) -> list[dict]:
    """One dict per preset (see the module docstring). ``quick``: 1 warm-up and 4 runs
    (else 3 and 20). ``progress(done, total, label)`` before each figure and at the end."""
    warmup, runs = (1, 4) if quick else (3, 20)
    records = []
    for done, preset in enumerate(presets):
        if progress is not None:
            progress(done, len(presets), f"cod:{detector} {preset}")
        records.append(
            _figure(
                detector=detector, preset=preset, batch_size=batch_size, warmup=warmup, runs=runs
            )
        )
    if progress is not None:
        progress(len(presets), len(presets), "done")
    return records
