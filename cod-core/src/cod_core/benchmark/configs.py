"""The engine configs of the models ``cod run`` trains (built on the engine's ``tiny``/``kitti`` bases)."""

from __future__ import annotations

from typing import Any

from cod_core.benchmark.plan import CLASS_NAMES, KITTI_DEFAULT_EPOCHS, RunPlan, Training
from cod_core.engine.config import override_text


def training_overrides(*, plan: RunPlan, training: Training, data: dict[str, Any]) -> list[str]:
    """``section.key=value`` overrides of one training."""
    s = plan.settings
    values: dict[str, Any] = {
        "seed": s.seed,
        "model.kind": training.kind,
        "model.detector": s.detector,
        "model.preset": s.preset,
        "model.class_names": list(CLASS_NAMES),
        "data.dataset": data["dataset"],
        "data.root": data["root"],
        "data.train_split": "train",
        # the engine's end-of-training check runs on a few TRAINING frames: the validation split
        # is the benchmark's test split, never seen before the predict stage (no model selection)
        "data.val_split": "train",
        "eval.max_frames": 8,
        "data.calibration_noise": training.calibration_noise,
        "data.class_balanced": s.class_balanced,
        "data.train_crop": s.train_crop,
        "optimization.batch_size": plan.budget.batch_size,
        "eval.every_epochs": 0,
        "runtime.devices": s.devices,
        **plan.recipe,
    }
    if s.preset == "kitti" and not s.quick:
        values["optimization.epochs"] = s.epochs or KITTI_DEFAULT_EPOCHS
        values["optimization.max_steps"] = 0
    else:
        values["optimization.max_steps"] = training.steps
        values["runtime.threads"] = 1
        values["runtime.num_workers"] = 0
        # the small synthetic set is read once, not once per epoch (the loader is in-process)
        values["data.cache_frames"] = True
    # TOML's own escaping: json.dumps wrote an emoji in a path as surrogates TOML refuses
    return [override_text(key, v) for key, v in values.items()]


def config_base(plan: RunPlan) -> str:
    """The engine's built-in config the trainings start from."""
    return "kitti" if plan.settings.preset == "kitti" else "tiny"


def training_config(*, plan: RunPlan, training: Training, data: dict[str, Any]) -> dict[str, Any]:
    """The resolved engine config of one training."""
    from cod_core.engine import load_run_config

    return load_run_config(
        config_base(plan), overrides=training_overrides(plan=plan, training=training, data=data)
    )
