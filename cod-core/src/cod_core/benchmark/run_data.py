"""The data of one ``cod run``: the user's dataset root, checked for held-out validation
frames, or the synthetic set of the run's format, generated once into the cache."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from rich.console import Console

from cod_core.benchmark.plan import RunPlan
from cod_core.benchmark.progress import frame_progress
from cod_core.errors import CodInputError

#: split lists a dataset root may hold (KITTI reads ImageSets; DAIR-V2X-I split_data.json first)
SPLIT_LISTS: tuple[str, ...] = ("split_data.json", "ImageSets/train.txt", "ImageSets/val.txt")


def split_lists_digest(root: Path) -> str:
    """A digest of the split lists ``root`` holds (their names and contents): a run records
    it, so that a run folder is not finished on another split of the same root."""
    import hashlib

    digest = hashlib.sha256()
    for name in SPLIT_LISTS:
        path = root / name
        if path.is_file():
            digest.update(name.encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()[:16]


def check_held_out(train: Any, val: Any, *, root: Path) -> None:
    """Refuse a user dataset with an empty split, or whose ``val`` split shares frames with
    ``train``: the benchmark reports held-out numbers. A root without split lists puts every
    frame in every split. Datasets without ``frame_ids`` (a plugin's may not name its frames)
    are checked for emptiness only."""
    for name, split in (("train", train), ("val", val)):
        if len(split) == 0:
            raise CodInputError(f"the {name} split holds no frames", path=root)
    from cod_core.engine.evaluation import shared_frames

    shared = shared_frames(train, val)
    if not shared:
        return
    overlap = (
        f"the train and val splits share {len(shared)} of the {len(val)} val frames"
        f" (first: {min(shared)}), so the validation frames are not held out"
    )
    lists = [name for name in SPLIT_LISTS if (root / name).exists()]
    if lists:
        raise CodInputError(
            f"{overlap}: make the split lists ({', '.join(lists)}) disjoint", path=root
        )
    raise CodInputError(
        f"{overlap} (a root without split lists puts every frame in both): add"
        " ImageSets/train.txt and val.txt — for real KITTI the standard 3712/3769 lists"
        f" (OpenPCDet's data/kitti/ImageSets) — or `cod data split {root}` for a set of"
        " independent frames (a random frame-level split)",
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
