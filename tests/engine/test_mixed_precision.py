"""The training step's mixed-precision path (``optimization.amp``), which the engine takes on
CUDA only: here it runs on CPU autocast, with the settings a GPU would get."""

from __future__ import annotations

import json
import math

import pytest
import torch

from cod_core.engine import train
from cod_core.engine.checkpoint import read_checkpoint
from cod_core.mixed_precision import autocast_settings, load_scaler_state


def _train_losses(out_dir) -> list[dict]:
    lines = (out_dir / "log.jsonl").read_text().splitlines()
    return [r for r in map(json.loads, lines) if r["type"] == "train"]


def test_amp_is_off_on_cpu_and_when_disabled() -> None:
    assert autocast_settings(torch.device("cpu"), enabled=True) == (False, torch.float32)
    assert autocast_settings(torch.device("cuda"), enabled=False) == (False, torch.float32)


@pytest.mark.parametrize(
    "dtype",
    [pytest.param(torch.bfloat16, id="bf16"),
     pytest.param(torch.float16, id="fp16-gradient-scaler", marks=pytest.mark.slow)],
)  # fmt: skip
def test_a_mixed_precision_training_runs_and_tracks_the_float32_one(
    run_config, tmp_path, monkeypatch, dtype
) -> None:
    config = run_config("optimization.max_steps=2", "eval.precise_bn_frames=0", kind="cod")
    plain = train(config, out_dir=tmp_path / "fp32", progress=False)
    monkeypatch.setattr(
        "cod_core.engine.mixed_precision_step.autocast_settings",
        lambda device, enabled: (enabled, dtype),
    )
    mixed = train(config, out_dir=tmp_path / "amp", progress=False)
    assert plain.steps == mixed.steps == 2
    first_plain, first_mixed = (_train_losses(tmp_path / d)[0] for d in ("fp32", "amp"))
    assert first_plain["step"] == first_mixed["step"] == 1
    # the same weights and batch: the first loss differs by rounding only, so autocast was on
    assert first_mixed["loss"] != first_plain["loss"]
    assert math.isclose(first_mixed["loss"], first_plain["loss"], rel_tol=0.05)
    assert all(math.isfinite(r["loss"]) for r in _train_losses(tmp_path / "amp"))
    state = read_checkpoint(mixed.last_checkpoint)
    weights = state["model"]
    assert all(v.dtype == torch.float32 for v in weights.values() if v.is_floating_point())
    assert all(torch.isfinite(v).all() for v in weights.values() if v.is_floating_point())
    scaler_used = bool(state["scaler"])  # GradScaler's state is empty when it is disabled
    assert scaler_used == (dtype == torch.float16)


def test_a_float16_gpu_is_not_given_emulated_bfloat16(monkeypatch) -> None:
    """torch's ``is_bf16_supported()`` says yes on any GPU that can store bfloat16 (V100, T4),
    where its arithmetic is emulated; only native support picks bfloat16."""
    calls = []

    def supported(including_emulation: bool = True) -> bool:
        calls.append(including_emulation)
        return including_emulation  # an emulating GPU: yes only when emulation counts

    monkeypatch.setattr(torch.cuda, "is_bf16_supported", supported)
    assert autocast_settings(torch.device("cuda"), enabled=True) == (True, torch.float16)
    assert calls == [False]


def test_a_checkpoint_resumes_with_another_precision() -> None:
    """The empty state of a disabled scaler (a float32 or bfloat16 run) does not fail a resume
    with float16, and a float16 run's state does not fail one without a scaler."""
    enabled, disabled = torch.amp.GradScaler("cpu"), torch.amp.GradScaler("cpu", enabled=False)
    with pytest.raises(RuntimeError):
        enabled.load_state_dict(disabled.state_dict())  # what the engine used to do
    load_scaler_state(enabled, disabled.state_dict())
    assert enabled.get_scale() == 65536.0  # a fresh scale
    saved = torch.amp.GradScaler("cpu", init_scale=512.0)  # a float16 run's scale
    load_scaler_state(enabled, saved.state_dict())
    assert enabled.get_scale() == 512.0
    load_scaler_state(disabled, saved.state_dict())
    assert not disabled.is_enabled()
