"""One conformance test suite, parametrized over every registered detector (timm's test_models style).

A third-party detector installed as a ``cod`` plugin is collected here too and gets these checks
for free: its presets build, forward and backward on a toy batch, Detector3D output shapes in
training and eval mode, an empty point cloud, a batch without any point that still runs every
layer (distributed training), determinism in eval, float32 losses and boxes under autocast
(mixed-precision training).
"""

from __future__ import annotations

import dataclasses

import pytest
import torch

from cod_core.detector import Detector3D, Detector3DOutput
from cod_core.plugins import list_detectors, registry
from cod_core.structures import Detections3D, collate
from cod_core.testing import toy_frames

BUILTIN = {"pointpillars", "second", "pillarnet", "centerpoint"}
DETECTOR_NAMES = sorted(spec.name for spec in list_detectors())
CLASS_NAMES = ("Car", "Pedestrian", "Cyclist")


def test_builtin_detectors_are_registered_without_errors() -> None:
    assert set(DETECTOR_NAMES) >= BUILTIN
    errors = {
        i.name: i.error
        for i in registry().plugin_infos()
        if i.error and i.distribution == "cod-detectors"
    }
    assert not errors


@pytest.fixture(scope="module")
def toy_batch():
    torch.manual_seed(0)
    return collate(toy_frames(2, seed=11, class_names=CLASS_NAMES), image_size=None)


def _spec(name: str):
    return next(spec for spec in list_detectors() if spec.name == name)


def _check_detections(output: Detector3DOutput, batch_size: int, num_classes: int) -> None:
    assert isinstance(output, Detector3DOutput)
    assert len(output.detections) == batch_size
    for det in output.detections:
        assert isinstance(det, Detections3D)
        assert (
            det.boxes.shape[1] == 7
            and det.boxes.shape[0] == det.scores.shape[0] == det.labels.shape[0]
        )
        assert not det.boxes.requires_grad and not det.scores.requires_grad
        assert torch.isfinite(det.boxes).all() and torch.isfinite(det.scores).all()
        assert det.labels.dtype == torch.int64
        if len(det):
            assert int(det.labels.min()) >= 0 and int(det.labels.max()) < num_classes
            assert float(det.scores.min()) >= 0.0 and float(det.scores.max()) <= 1.0
            assert (det.boxes[:, 3:6] > 0).all()


@pytest.mark.parametrize("name", DETECTOR_NAMES)
def test_every_preset_builds(name: str) -> None:
    spec = _spec(name)
    assert "tiny" in spec.presets and spec.description
    for preset in spec.presets:
        model = spec.create(preset, CLASS_NAMES)
        assert isinstance(model, torch.nn.Module) and isinstance(model, Detector3D)
        assert tuple(model.class_names) == CLASS_NAMES
    with pytest.raises(KeyError, match="no preset"):
        spec.create("no-such-preset", CLASS_NAMES)


@pytest.mark.parametrize("name", DETECTOR_NAMES)
def test_train_forward_backward(name: str, toy_batch) -> None:
    torch.manual_seed(0)
    model = _spec(name).create("tiny", CLASS_NAMES)
    model.train()
    output = model(toy_batch)
    _check_detections(output, len(toy_batch), len(CLASS_NAMES))
    params = [p for p in model.parameters() if p.requires_grad]
    if not params:  # a non-learned detector has nothing to train
        assert output.losses == {}
        return
    assert output.losses, "a learned detector must return losses when the batch has targets"
    for key, loss in output.losses.items():
        assert loss.dim() == 0 and torch.isfinite(loss), key
    sum(output.losses.values()).backward()
    grads = [p.grad for p in params if p.grad is not None]
    assert grads and all(torch.isfinite(g).all() for g in grads)
    assert any(g.abs().sum() > 0 for g in grads)


@pytest.mark.parametrize("name", DETECTOR_NAMES)
def test_a_step_that_reads_only_losses_trains_the_same(name: str, toy_batch) -> None:
    """``Batch.needs_detections=False`` (the engine's training step) may skip decoding in
    training mode, never change the losses; eval mode decodes whatever the flag says."""
    model = _spec(name).create("tiny", CLASS_NAMES).train()
    losses_only = dataclasses.replace(toy_batch, needs_detections=False)
    torch.manual_seed(0)
    full = model(toy_batch)
    torch.manual_seed(0)
    lean = model(losses_only)
    assert full.losses.keys() == lean.losses.keys()
    assert all(torch.equal(full.losses[k], lean.losses[k]) for k in full.losses)
    _check_detections(lean, len(toy_batch), len(CLASS_NAMES))  # one (maybe empty) per sample
    model.eval()
    with torch.no_grad():
        a, b = model(toy_batch), model(losses_only)
    for x, y in zip(a.detections, b.detections, strict=True):
        assert torch.equal(x.boxes, y.boxes) and torch.equal(x.scores, y.scores)


@pytest.mark.parametrize("name", DETECTOR_NAMES)
def test_eval_detections_are_deterministic(name: str, toy_batch) -> None:
    torch.manual_seed(0)
    model = _spec(name).create("tiny", CLASS_NAMES).eval()
    with torch.no_grad():
        first, second = model(toy_batch), model(toy_batch)
    _check_detections(first, len(toy_batch), len(CLASS_NAMES))
    for a, b in zip(first.detections, second.detections):
        assert (
            torch.equal(a.boxes, b.boxes)
            and torch.equal(a.scores, b.scores)
            and torch.equal(a.labels, b.labels)
        )


@pytest.mark.parametrize("name", DETECTOR_NAMES)
def test_empty_point_cloud(name: str) -> None:
    frames = toy_frames(2, seed=5, class_names=CLASS_NAMES)
    frames[1].points = frames[1].points[:0]
    batch = collate(frames, image_size=None)
    model = _spec(name).create("tiny", CLASS_NAMES)
    for training in (True, False):
        model.train(training)
        with torch.set_grad_enabled(training):
            output = model(batch)
        _check_detections(output, 2, len(CLASS_NAMES))
        assert len(output.detections[1]) == 0


@pytest.mark.parametrize("points", [0, 1])
@pytest.mark.parametrize("name", DETECTOR_NAMES)
def test_a_batch_with_no_or_one_point_runs_every_layer(name: str, points: int) -> None:
    """A rank of a distributed run whose whole batch has no point in range must still run
    every BatchNorm (SyncBatchNorm gathers statistics and reduces gradients across the ranks,
    in forward and backward) and give every parameter a gradient, zero or not; a plain
    BatchNorm must not count an input of no row or one (precise BN averages over counted
    batches; one row has no batch variance). See ``cod_detectors.ops.batch_norm``. Before, the
    built-in detectors skipped their norms and scatters on an empty batch, and the sparse
    ones failed on a single point ("Expected more than 1 value per channel")."""
    frames = toy_frames(2, seed=5, class_names=CLASS_NAMES)
    frames[0].points = frames[0].points[:points]
    frames[1].points = frames[1].points[:0]
    batch = collate(frames, image_size=None)
    torch.manual_seed(0)
    model = _spec(name).create("tiny", CLASS_NAMES).train()
    params = {n: p for n, p in model.named_parameters() if p.requires_grad}
    if not params:
        pytest.skip("a non-learned detector has nothing to train")
    norms = {n: m for n, m in model.named_modules()
             if isinstance(m, torch.nn.modules.batchnorm._BatchNorm)}  # fmt: skip
    stats = {n: (m.running_mean.clone(), m.running_var.clone(), int(m.num_batches_tracked))
             for n, m in norms.items() if m.track_running_stats}  # fmt: skip
    called, reached, few = set(), set(), set()

    def record(module_name):
        def hook(module, inputs, output):
            called.add(module_name)
            if inputs[0].numel() < 2 * inputs[0].shape[1]:  # no row or one
                few.add(module_name)
            if output.requires_grad:
                output.register_hook(lambda grad: reached.add(module_name))

        return hook

    for n, m in norms.items():
        m.register_forward_hook(record(n))
    output = model(batch)
    assert output.losses, "a learned detector must return losses when the batch has targets"
    sum(output.losses.values()).backward()
    assert sorted(set(norms) - called) == [], "BatchNorm layers not run on an empty batch"
    assert sorted(set(norms) - reached) == [], "BatchNorm outputs the loss does not reach"
    assert sorted(n for n, p in params.items() if p.grad is None) == []
    assert all(torch.isfinite(p.grad).all() for p in params.values())
    if name in BUILTIN - {"pointpillars"}:  # their sparse layers get (0, C) or (1, C) rows
        assert few  # (a PointPillars pillar has 32 point rows, padded: 0 pillars, 0 rows)
    if name == "pointpillars" and points == 0:
        assert few
    for n in few & set(stats):
        m, (mean, var, count) = norms[n], stats[n]
        assert torch.equal(m.running_mean, mean) and torch.equal(m.running_var, var), n
        assert int(m.num_batches_tracked) == count, n


#: bfloat16, which the engine picks on a GPU that has it; float16 (older GPUs) in the slow suite
AUTOCAST_DTYPES = [
    pytest.param(torch.bfloat16, id="bf16"),
    pytest.param(torch.float16, id="fp16", marks=pytest.mark.slow),
]


@pytest.mark.parametrize("dtype", AUTOCAST_DTYPES)
@pytest.mark.parametrize("name", DETECTOR_NAMES)
def test_under_autocast_losses_and_detections_are_float32(name: str, dtype, toy_batch) -> None:
    """Mixed-precision training (``optimization.amp`` on CUDA; CPU autocast stands in here):
    the features may be low precision, the losses and the decoded boxes may not (a bfloat16
    box centre at x = 40 m is rounded to a 0.25 m grid; a float16 loss sum overflows at
    65504), see
    :mod:`cod_core.mixed_precision`."""
    torch.manual_seed(0)
    model = _spec(name).create("tiny", CLASS_NAMES).train()
    with torch.autocast("cpu", dtype=dtype):
        output = model(toy_batch)
    _check_detections(output, len(toy_batch), len(CLASS_NAMES))
    for key, loss in output.losses.items():
        assert loss.dtype == torch.float32 and loss.dim() == 0 and torch.isfinite(loss), key
    for det in output.detections:
        assert det.boxes.dtype == det.scores.dtype == torch.float32
    if output.losses:
        sum(output.losses.values()).backward()
        grads = [p.grad for p in model.parameters() if p.grad is not None]
        assert grads and all(g.dtype == torch.float32 and torch.isfinite(g).all() for g in grads)
    model.eval()
    with torch.no_grad(), torch.autocast("cpu", dtype=dtype):
        output = model(toy_batch)
    _check_detections(output, len(toy_batch), len(CLASS_NAMES))
    assert all(d.boxes.dtype == d.scores.dtype == torch.float32 for d in output.detections)
