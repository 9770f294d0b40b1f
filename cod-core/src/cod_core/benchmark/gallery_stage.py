"""The gallery of a run: the first validation frames with objects, COD vs projection,
true calibration vs the ``paper`` noise (:mod:`cod_core.benchmark.gallery` draws them)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from cod_core.benchmark.gallery import GalleryCell, write_gallery

if TYPE_CHECKING:
    from cod_core.benchmark.stages import BenchmarkRun


def gallery_frames(dataset: str, root: Path, count: int) -> list:
    """The first ``count`` validation frames that hold at least one labelled object."""
    from cod_core.plugins import get_dataset

    frames = get_dataset(dataset).build(root, "val")
    chosen = []
    for index in range(len(frames)):
        frame = frames[index]
        if frame.image is not None and frame.annotations is not None and len(frame.annotations):
            chosen.append(frame)
        if len(chosen) == count:
            break
    return chosen


def write_run_gallery(run: BenchmarkRun, data: dict[str, Any]) -> list[Path]:
    """Write ``RUN/gallery/<frame_id>.png``; returns the paths."""
    from cod_core.engine.noise import parse_calibration_noise

    seed = run.plan.settings.seed
    grid = [
        [
            GalleryCell(
                title=f"{label}, {title}",
                result_dir=run.prediction_dir(f"{prefix}-{noise}"),
                noise=parse_calibration_noise(noise, seed=seed),
            )
            for noise, title in (("none", "true calibration"), ("paper", "paper noise"))
        ]
        for prefix, label in (("cod", "COD"), ("projection", "projection"))
    ]
    frames = gallery_frames(data["dataset"], Path(data["root"]), run.plan.budget.gallery_frames)
    return write_gallery(frames, grid, run.root / "gallery")
