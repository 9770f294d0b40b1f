"""Training: parameter groups, the schedule, the run's files, resume equal to an uninterrupted
run, checkpoint errors."""

from __future__ import annotations

import json
import shutil

import pytest
import torch

from cod_core.engine import CheckpointError, build_model, load_checkpoint, train
from cod_core.engine.checkpoint import read_checkpoint, write_checkpoint
from cod_core.engine.optim import LearningRateFactor, parameter_groups
from cod_core.errors import CodInputError
from cod_core.fusion import build_image_detector


def _log(out_dir, kind: str) -> list[dict]:
    lines = (out_dir / "log.jsonl").read_text().splitlines()
    return [r for r in map(json.loads, lines) if r["type"] == kind]


def test_parameter_groups_decay_only_weights_and_scale_the_backbone():
    model = build_image_detector(preset="tiny", class_names=("Car",))
    groups = parameter_groups(model, lr=1e-3, weight_decay=0.05, backbone_lr_mult=0.1)
    by_name = {g["name"]: g for g in groups}
    assert set(by_name) == {"backbone/decay", "backbone/no_decay", "model/decay", "model/no_decay"}
    assert by_name["backbone/decay"]["lr"] == pytest.approx(1e-4)
    assert by_name["model/decay"]["lr"] == 1e-3
    assert by_name["model/no_decay"]["weight_decay"] == 0.0
    assert all(p.ndim > 1 for p in by_name["model/decay"]["params"])
    ids = {id(p) for g in groups for p in g["params"]}
    assert ids == {id(p) for p in model.parameters() if p.requires_grad}  # each exactly once
    assert sum(len(g["params"]) for g in groups) == len(ids)
    embeddings = [m.weight for m in model.modules() if isinstance(m, torch.nn.Embedding)]
    no_decay = {id(p) for g in groups if g["weight_decay"] == 0 for p in g["params"]}
    assert embeddings and all(id(w) in no_decay for w in embeddings)


def test_schedule_warms_up_then_anneals():
    f = LearningRateFactor(total_steps=110, schedule="cosine", warmup_steps=10,
                           warmup_start_factor=0.1, min_lr_factor=0.01)  # fmt: skip
    assert f(0) == pytest.approx(0.1) and f(10) == pytest.approx(1.0)
    assert f(110) == pytest.approx(0.01) and f(60) == pytest.approx(0.505)
    one = LearningRateFactor(total_steps=100, schedule="onecycle", min_lr_factor=0.01)
    assert one(0) == pytest.approx(0.1) and one(30) == pytest.approx(1.0)
    assert one(100) == pytest.approx(0.01)
    assert max(one(s) for s in range(100)) == pytest.approx(1.0)


def test_train_writes_config_checkpoints_log_and_evaluates(run_config, tmp_path):
    config = run_config("eval.every_epochs=1", "optimization.ema=true")
    result = train(config, out_dir=tmp_path, progress=False)
    assert result.steps == 6 and not result.interrupted
    assert (tmp_path / "config.toml").is_file() and result.last_checkpoint.is_file()
    from cod_core.engine import load_run_config

    assert load_run_config(tmp_path / "config.toml") == config  # the resolved config, saved
    evals = _log(tmp_path, "eval")
    assert [e["step"] for e in evals] == [4, 6]  # 8 frames / batch 2 = 4 steps per epoch
    assert "map/3d/moderate" in evals[-1]["metrics"] and "cp/Car" in evals[-1]["metrics"]
    assert len(_log(tmp_path, "train")) == 6
    state = read_checkpoint(result.last_checkpoint)
    assert state["config"] == config and state["step"] == 6 and state["ema"] is not None
    assert {"torch", "cod-core"} <= set(state["versions"])
    model, loaded_config = load_checkpoint(result.last_checkpoint)
    ema_weights, evaluated = state["ema"]["module"], state["inference"]
    for name, value in model.state_dict().items():
        torch.testing.assert_close(value, evaluated[name], rtol=0, atol=0)  # what was evaluated
        if not name.endswith(("running_mean", "running_var", "num_batches_tracked")):
            torch.testing.assert_close(value, ema_weights[name], rtol=0, atol=0)  # the EMA
    assert any(not torch.equal(evaluated[k], ema_weights[k]) for k in evaluated
               if k.endswith("running_mean"))  # precise BN statistics  # fmt: skip
    assert loaded_config == config and result.best_checkpoint is not None


BALANCED = ("data.class_balanced=true", 'model.class_names=["Car", "Pedestrian", "Cyclist"]')


@pytest.mark.parametrize(("ema", "sampling"), [(False, ()), (True, ()), (False, BALANCED)])
def test_resume_reaches_the_uninterrupted_weights(run_config, tmp_path, ema, sampling):
    # stopped mid-epoch (3 of 4 steps); a class-balanced epoch is redrawn the same on resume
    config = run_config("eval.every_epochs=1", f"optimization.ema={str(ema).lower()}",
                        "data.augment=true", *sampling)  # fmt: skip
    full = train(config, out_dir=tmp_path / "full", progress=False)
    stopped = train(config, out_dir=tmp_path / "cut", progress=False, stop_at_step=3)
    assert stopped.interrupted and stopped.steps == 3
    resumed = train(config, out_dir=tmp_path / "cut", progress=False, resume=True)
    assert resumed.steps == 6
    a, b = read_checkpoint(full.last_checkpoint), read_checkpoint(resumed.last_checkpoint)
    for name, value in a["model"].items():
        torch.testing.assert_close(b["model"][name], value, rtol=0, atol=1e-6)
    for pa, pb in zip(a["optimizer"]["state"].values(), b["optimizer"]["state"].values()):
        torch.testing.assert_close(pb["exp_avg_sq"], pa["exp_avg_sq"], rtol=0, atol=1e-6)
    if ema:
        for name, value in a["ema"]["module"].items():
            torch.testing.assert_close(b["ema"]["module"][name], value, rtol=0, atol=1e-6)
    losses_full = [r["loss"] for r in _log(tmp_path / "full", "train")]
    losses_cut = [r["loss"] for r in _log(tmp_path / "cut", "train")]
    assert losses_cut == pytest.approx(losses_full, abs=1e-6)  # the next losses too
    assert a["scheduler"]["last_epoch"] == b["scheduler"]["last_epoch"] == 6


def test_a_resume_with_more_max_steps_continues_the_epoch_that_max_steps_ended(
    run_config, tmp_path
):
    """2 of an epoch's 4 steps, then ``--resume --max-steps 3``: the third step, as in a run of
    3 steps (a constant schedule, so that the step limit does not change the learning rates).
    Before, the epoch ended by max_steps counted as done: the resume trained nothing."""
    fixed = ("optimization.schedule='constant'", "optimization.warmup_steps=0")
    full = train(run_config(*fixed, "optimization.max_steps=3"), out_dir=tmp_path / "full",
                 progress=False)  # fmt: skip
    short = train(run_config(*fixed, "optimization.max_steps=2"), out_dir=tmp_path / "cut",
                  progress=False)  # fmt: skip
    assert short.steps == 2 and not short.interrupted
    state = read_checkpoint(short.last_checkpoint)
    assert (state["epoch"], state["epoch_step"]) == (0, 2)
    resumed = train(run_config(*fixed, "optimization.max_steps=3"), out_dir=tmp_path / "cut",
                    progress=False, resume=True)  # fmt: skip
    assert resumed.steps == 3
    a, b = read_checkpoint(full.last_checkpoint), read_checkpoint(resumed.last_checkpoint)
    for name, value in a["model"].items():
        torch.testing.assert_close(b["model"][name], value, rtol=0, atol=1e-6, msg=name)
    # a checkpoint written before this rule closed the epoch (epoch 1, step 0 of it): a resume
    # with more steps still trains them (from the next epoch's order, so not bit-equal)
    old = tmp_path / "old"
    shutil.copytree(tmp_path / "cut", old)
    state = read_checkpoint(old / "checkpoints" / "last.pt")
    state["step"], state["epoch"], state["epoch_step"] = 2, 1, 0
    write_checkpoint(old / "checkpoints" / "last.pt", state)
    again = train(run_config(*fixed, "optimization.max_steps=3"), out_dir=old, progress=False,
                  resume=True)  # fmt: skip
    assert again.steps == 3


def test_resume_refuses_another_detector_and_damaged_files(run_config, tmp_path):
    train(run_config("optimization.max_steps=1"), out_dir=tmp_path, progress=False)
    with pytest.raises(CodInputError, match="already holds a run"):  # never overwritten
        train(run_config("optimization.max_steps=1"), out_dir=tmp_path, progress=False)
    other = run_config("optimization.max_steps=2", "model.detector=second")
    with pytest.raises(CheckpointError, match="another model: detector is 'pointpillars'"):
        train(other, out_dir=tmp_path, progress=False, resume=True)
    classes = run_config("optimization.max_steps=2", "model.class_names=['Car','Cyclist']")
    with pytest.raises(CheckpointError, match="class_names"):
        train(classes, out_dir=tmp_path, progress=False, resume=True)
    last = tmp_path / "checkpoints" / "last.pt"
    data = last.read_bytes()
    last.write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="corrupt, truncated, or no torch file") as info:
        load_checkpoint(last)
    assert "\n" not in str(info.value) and str(last) in str(info.value)
    last.write_bytes(b"garbage")
    with pytest.raises(CheckpointError, match="corrupt, truncated, or no torch file"):
        load_checkpoint(last)
    torch.save({"weights": 1}, last)
    with pytest.raises(CheckpointError, match="not a COD checkpoint"):
        load_checkpoint(last)
    with pytest.raises(CheckpointError, match="not found"):
        load_checkpoint(tmp_path / "missing.pt")


def test_expected_identity_and_weights_that_do_not_fit(run_config, tmp_path):
    config = run_config("optimization.max_steps=1")
    train(config, out_dir=tmp_path, progress=False)
    last = tmp_path / "checkpoints" / "last.pt"
    expected = {**read_checkpoint(last)["identity"], "detector": "centerpoint"}
    with pytest.raises(CheckpointError, match="detector is 'pointpillars'"):
        load_checkpoint(last, expected=expected)
    state = read_checkpoint(last)
    other = build_model(run_config("model.detector=second")).state_dict()
    state["model"] = state["inference"] = other
    from cod_core.engine.checkpoint import write_checkpoint

    write_checkpoint(last, {k: v for k, v in state.items() if k not in ("format", "versions",
                                                                        "format_version")})  # fmt: skip
    with pytest.raises(CheckpointError, match="weights do not fit the model"):
        load_checkpoint(last)


def test_an_older_checkpoints_gpu_states_restore_on_fewer_gpus(monkeypatch):
    """Checkpoints before per-rank states held every visible GPU's generator state; resumed
    where fewer GPUs are visible, only those are restored (torch raised IndexError)."""
    from cod_core.engine.checkpoint import capture_rng, restore_rng

    restored = []
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 1)
    monkeypatch.setattr(torch.cuda, "set_rng_state", lambda s, d: restored.append((s, d)))
    gpus = [torch.full((4,), 7, dtype=torch.uint8), torch.full((4,), 9, dtype=torch.uint8)]
    restore_rng({**capture_rng(), "cuda": gpus})  # saved by a run that saw two GPUs
    assert len(restored) == 1 and restored[0][1] == 0 and torch.equal(restored[0][0], gpus[0])
    restored.clear()
    restore_rng({**capture_rng(), "cuda": gpus}, torch.device("cuda", 1))  # rank 1's GPU only
    assert len(restored) == 1 and torch.equal(restored[0][0], gpus[1])
    assert restored[0][1] == torch.device("cuda", 1)
    restored.clear()
    one = torch.full((4,), 3, dtype=torch.uint8)  # a per-process state: onto this rank's GPU
    restore_rng({**capture_rng(), "cuda": one}, torch.device("cuda", 0))
    assert len(restored) == 1 and torch.equal(restored[0][0], one)


def test_each_rank_resumes_its_own_random_states():
    from cod_core.engine.checkpoint import rank_rng

    states = [{"torch": "rank0"}, {"torch": "rank1"}]
    checkpoint = {"rng": states[0], "rng_ranks": states}
    assert rank_rng(checkpoint, rank=1, world=2) is states[1]
    assert rank_rng(checkpoint, rank=0, world=2) is states[0]
    assert rank_rng(checkpoint, rank=2, world=4) is states[0]  # another world size: rank 0's
    assert rank_rng({"rng": states[0]}, rank=1, world=2) is states[0]  # an older checkpoint


def test_val_frames_that_are_train_frames_are_a_warning(run_config, synthetic_root, tmp_path):
    """A root without split lists puts every frame in both splits: ``cod run`` refuses it,
    ``cod train`` warns once (terminal and log) that its evaluations score training frames."""
    root = tmp_path / "root"
    shutil.copytree(synthetic_root, root)
    shutil.rmtree(root / "ImageSets")
    config = run_config(f"data.root='{root}'", "optimization.max_steps=1", "eval.every_epochs=1")
    train(config, out_dir=tmp_path / "run", progress=False)
    warnings = _log(tmp_path / "run", "warning")
    assert len(warnings) == 1
    assert warnings[0]["message"].startswith("10 of the 10 val frames are train frames too")
    held_out = run_config("optimization.max_steps=1", "eval.every_epochs=1")
    train(held_out, out_dir=tmp_path / "held_out", progress=False)
    assert _log(tmp_path / "held_out", "warning") == []
