"""A diverged training (its loss NaN or infinite, its outputs non-finite where they are matched,
its weights non-finite after a step) stops at that step, in one line naming the step and what
is not finite, and saves nothing: never NaN weights scored as a model that finds nothing; and a
checkpoint with NaN weights does not load."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from click.testing import CliRunner

from cod_core.cli.main import build_cli
from cod_core.engine import train
from cod_core.engine.divergence import TrainingDivergedError, check_finite_loss, divergence_error

# a step of this size makes the PointPillars weights overflow at once (AdamW steps ~lr)
EXPLODING = ("optimization.lr=1e30", "optimization.grad_clip=0", "optimization.schedule='constant'")


def test_a_finite_loss_passes_and_a_non_finite_one_names_its_parts(tmp_path):
    check_finite_loss(3.5, {"a": 1.0, "b": 2.5}, step=1, epoch=0, checkpoints=tmp_path)
    with pytest.raises(TrainingDivergedError, match=r"at step 7 \(epoch 2\); not finite: b=nan\. "):
        check_finite_loss(
            math.nan, {"a": 1.0, "b": math.nan}, step=7, epoch=2, checkpoints=tmp_path
        )
    with pytest.raises(TrainingDivergedError, match="no single part"):
        check_finite_loss(math.inf, {"a": 3e38, "b": 3e38}, step=1, epoch=0, checkpoints=tmp_path)
    # a distributed training stops on every process: the ones whose own loss is finite say so
    other = divergence_error(1.0, {"a": 1.0}, step=3, epoch=0, checkpoints=tmp_path)
    assert "the loss of another process is not finite at step 3" in str(other)


def test_training_stops_at_the_first_non_finite_loss_without_saving(run_config, tmp_path):
    config = run_config(*EXPLODING)  # 8 frames, batch 2: the first checkpoint is after step 4
    with pytest.raises(TrainingDivergedError) as caught:
        train(config, out_dir=tmp_path, progress=False)
    message = str(caught.value)
    assert "at step 2 (epoch 0)" in message and "loss_cls=nan" in message
    assert not (tmp_path / "checkpoints" / "last.pt").exists()
    log = (tmp_path / "log.jsonl").read_text()
    assert log.count('"type": "train"') == 1  # step 1 (finite) was logged, nothing after it
    assert '"type": "diverged"' in log and '"step": 2' in log  # what torchrun's caller reads


def test_cod_train_says_it_in_one_line(synthetic_root: Path, tmp_path):
    sets = [arg for value in EXPLODING for arg in ("--set", value)]
    result = CliRunner().invoke(
        build_cli(),
        ["train", "--lidar-only", "--data-root", str(synthetic_root), "--set",
         "data.options.frames=10", "--max-steps", "6", "--workers", "0", *sets,
         "--set", "eval.every_epochs=0", "--out", str(tmp_path), "--no-progress"],
    )  # fmt: skip
    assert result.exit_code == 1, result.output
    assert result.output.startswith("Error: the loss is nan at step 2")
    assert len(result.output.strip().splitlines()) == 1 and "Traceback" not in result.output


def test_weights_made_non_finite_by_the_last_step_are_not_saved(run_config, tmp_path):
    """The loss of the last step is finite (about 1e25), its update is not: the loss check
    sees that only in a step after, which this run does not have. Before, the run ended rc 0
    with 543 non-finite weights in last.pt."""
    config = run_config("optimization.lr=1e8", "optimization.max_steps=3")
    with pytest.raises(TrainingDivergedError, match="weight tensors are not finite after step 3"):
        train(config, out_dir=tmp_path, progress=False)
    assert not (tmp_path / "checkpoints" / "last.pt").exists()
    assert '"type": "diverged"' in (tmp_path / "log.jsonl").read_text()


def test_non_finite_outputs_in_the_matcher_are_a_divergence(run_config, tmp_path):
    """RT-DETR's matcher met NaN logits before the loss; before, scipy's "matrix contains
    invalid numeric entries" left a traceback."""
    config = run_config("optimization.lr=1e8", "optimization.max_steps=3", kind="image")
    with pytest.raises(TrainingDivergedError, match="matching cost of sample 0 is not finite"):
        train(config, out_dir=tmp_path, progress=False)
    assert not (tmp_path / "checkpoints" / "last.pt").exists()


def test_a_checkpoint_with_non_finite_weights_does_not_load(run_config, tmp_path):
    """Before, a NaN checkpoint predicted rc 0, results for every frame."""
    from cod_core.engine.checkpoint import CheckpointError, load_checkpoint, read_checkpoint
    from cod_core.engine.checkpoint import write_checkpoint as write

    result = train(run_config("optimization.max_steps=1"), out_dir=tmp_path, progress=False)
    state = read_checkpoint(result.last_checkpoint)
    for weights in (
        state["model"],
        state.get("inference") or {},
        (state.get("ema") or {}).get("module", {}),
    ):
        for value in weights.values():
            if value.is_floating_point():
                value.fill_(float("nan"))
    write(tmp_path / "nan.pt", state)
    with pytest.raises(CheckpointError, match=r"nan\.pt: .* weight tensors are not finite"):
        load_checkpoint(tmp_path / "nan.pt")
