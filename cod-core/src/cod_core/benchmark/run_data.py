"""The data of one ``cod run``: the user's dataset root, checked for held-out validation
frames, or the synthetic set of the run's format, generated once into the cache."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from rich.console import Console

from cod_core.benchmark.plan import RunPlan
from cod_core.benchmark.progress import frame_progress
from cod_core.errors import CodInputError


def check_held_out(train: Any, val: Any, *, root: Path) -> None:
    """Refuse a user dataset whose ``val`` split shares frames with ``train``: the benchmark
    reports held-out numbers. A root without split lists puts every frame in every split.
    Datasets without ``frame_ids`` (a plugin's may not name its frames) are not checked."""
    train_ids, val_ids = getattr(train, "frame_ids", None), getattr(val, "frame_ids", None)
    if train_ids is None or val_ids is None:
        return
    shared = set(map(str, train_ids)) & set(map(str, val_ids))
    if shared:
        raise CodInputError(
            f"the train and val splits share {len(shared)} of the {len(val_ids)} val frames"
            f" (first: {min(shared)}), so the validation frames are not held out; write"
            f" disjoint split lists with `cod data split {root}` (or ImageSets/train.txt and"
            " val.txt yourself)",
            path=root,
        )


def prepare_run_data(plan: RunPlan, *, console: Console) -> dict[str, Any]:
    """The data stage's record: root, dataset, source and frame counts (and, for a synthetic
    set, its generator options). A user root must hold disjoint ``train`` and ``val`` splits."""
    s, budget = plan.settings, plan.budget
    if s.data_root is not None:
        from cod_core.plugins import get_dataset

        root = Path(s.data_root).expanduser().resolve()
        if not root.is_dir():
            raise CodInputError("data root not found", path=root)
        spec = get_dataset(s.dataset)
        train = spec.build(root, "train", lidar_only=True)
        val = spec.build(root, "val", lidar_only=True)
        check_held_out(train, val, root=root)
        return {
            "root": str(root),
            "dataset": s.dataset,
            "source": "user data",
            "train_frames": len(train),
            "val_frames": len(val),
        }
    from cod_core.benchmark.synthetic_cache import ensure_synthetic

    options = {
        "format": s.dataset,
        "frames": budget.train_frames + budget.val_frames,
        "seed": s.data_seed,
        "split": {"train": budget.train_frames, "val": budget.val_frames},
    }
    if s.dataset == "dair-v2x-i":
        from cod_core.benchmark.plan import DAIR_CALIBRATION_ERROR
        from cod_datasets.synthetic import DEFAULT_DAIR_IMAGE_SCALE

        # half resolution (intrinsics scaled, DAIR's format kept): 1920x1080 renders ~2 frames/s
        options["image_scale"] = DEFAULT_DAIR_IMAGE_SCALE
        options["calibration_error_deg"], options["calibration_error_m"] = DAIR_CALIBRATION_ERROR
    with frame_progress("synthetic data", options["frames"]) as update:
        root, generated = ensure_synthetic(options, on_frame=update)
    console.print(f"synthetic {s.dataset} data: {'generated' if generated else 'cached'} in {root}")
    return {
        "root": str(root),
        "dataset": s.dataset,
        "source": f"synthetic, seed {s.data_seed}, {'generated' if generated else 'from the cache'}",
        "train_frames": budget.train_frames,
        "val_frames": budget.val_frames,
        "options": options,
    }
