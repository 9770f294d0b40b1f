"""The GPU path's tensor placement, checked on the CPU in a simulation of CUDA
(:mod:`simulated_cuda`): every registered detector alone and inside COD, and RT-DETR, take a
training forward on a "CUDA" batch and predict it (decoding, the fusion's queries, the
projection and matching baselines, the result rows), and no op mixes a CUDA tensor with a
CPU one. A third-party detector plugin gets the check for free."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import pytest
import torch

from cod_core.engine.evaluation import result_objects
from cod_core.engine.models import build_model, input_size
from cod_core.fusion import baselines
from cod_core.plugins import list_detectors
from cod_core.structures import collate
from cod_core.testing import toy_frames

sys.path.insert(0, str(Path(__file__).parent))
from simulated_cuda import CUDA, SimulatedCuda

CLASSES = ("Car",)
MODELS = [("image", "pointpillars")] + [
    (kind, spec.name) for spec in list_detectors() for kind in ("lidar", "cod")
]


def _keep_every_detection(model: torch.nn.Module, kind: str) -> None:
    """Score thresholds of the built-in heads and of the fusion at 0, so that an untrained
    model still decodes, builds queries and writes rows (a plugin keeps its own)."""
    detector = {"cod": getattr(model, "detector3d", None), "lidar": model}.get(kind)
    head = getattr(detector, "head", None)
    if hasattr(head, "decode_config"):
        head.decode_config = dataclasses.replace(head.decode_config, score_threshold=0.0)
    if hasattr(head, "score_thresh"):
        head.score_thresh = 0.0
    if kind == "cod":
        model.fusion = dataclasses.replace(model.fusion, score_threshold=0.0,
                                           image_only_score_threshold=0.0)  # fmt: skip
    if kind in ("cod", "image"):
        model.postprocessor.score_threshold = 0.0


def test_the_simulation_reports_what_a_gpu_refuses() -> None:
    with SimulatedCuda() as sim:
        on_gpu = torch.ones(3).to("cuda")
        assert on_gpu.device == CUDA and on_gpu.is_cuda
        assert torch.zeros(2, device=on_gpu.device).device == CUDA
        _ = on_gpu + torch.ones(()), on_gpu[torch.tensor([0, 1])], on_gpu.cpu() + torch.ones(3)
        assert sim.reports == []  # a 0-dim CPU scalar, a CPU index and .cpu() are fine
        _ = on_gpu + torch.ones(3)
        torch.ones(3)[on_gpu.long()]
        on_gpu.numpy()
    assert [problem for problem, _, _ in sim.reports] == [
        "CUDA and CPU tensors in one op",
        "a CPU tensor indexed by a CUDA tensor",
        "numpy() of a CUDA tensor",
    ]


@pytest.mark.parametrize(("kind", "detector"), MODELS, ids=[f"{k}-{d}" for k, d in MODELS])
def test_training_and_prediction_keep_every_tensor_on_the_models_device(kind, detector) -> None:
    torch.manual_seed(0)
    config = {"model": {"kind": kind, "detector": detector, "preset": "tiny",
                        "class_names": list(CLASSES), "overrides": {}}}  # fmt: skip
    model = build_model(config)
    _keep_every_detection(model, kind)
    frames = toy_frames(2, seed=0, class_names=CLASSES, with_images=True, ground_points=500)
    batch = collate(frames, input_size(model))
    sim = SimulatedCuda()
    sim.move_module(model)
    model.train()
    with sim:
        losses = model(batch.to("cuda")).losses
    if any(p.requires_grad for p in model.parameters()):
        sum(losses.values()).backward()
    model.eval()
    rows = 0
    with torch.no_grad(), sim:
        on_gpu = batch.to("cuda")
        on_gpu.targets = None
        assert sim.on_cuda(on_gpu.points[0]) and on_gpu.points[0].device == CUDA
        out = model(on_gpu)
        rows = sum(len(r) for r in result_objects(kind, out.detections, batch, CLASSES))
        if kind == "lidar":
            baselines.projection(out.detections, on_gpu)
        if kind == "cod":
            baselines.projection(out.detections3d, on_gpu)
            image_only = [d.image_only for d in out.detections]
            baselines.matching(out.detections3d, image_only, on_gpu)
    assert sim.reports == [], sim.reports[:5]
    if detector != "bev-cluster" or kind == "image":
        assert rows > 0  # decoding and the result rows really ran


def test_prediction_runs_on_the_gpu_and_writes_what_the_cpu_writes(
    run_config, tmp_path, monkeypatch
):
    """``predict_methods`` on a "CUDA" device (``auto`` with a GPU): models and batches moved,
    no mixed op, and the same result files as on the CPU."""
    import importlib

    from cod_core.engine import train

    predict_module = importlib.import_module("cod_core.engine.predict")
    trained = {
        kind: train(run_config(kind=kind), out_dir=tmp_path / kind, progress=False).last_checkpoint
        for kind in ("cod", "lidar", "image")
    }
    passes = [
        (trained["cod"], None, ("cod", "projection")),
        (trained["lidar"], trained["image"], ("projection", "matching")),
    ]
    for checkpoint, image_checkpoint, methods in passes:
        cpu = {m: tmp_path / f"cpu-{checkpoint.parts[-3]}-{m}" for m in methods}
        predict_module.predict_methods(checkpoint=checkpoint, out_dirs=cpu, progress=False,
                                       image_checkpoint=image_checkpoint, device="cpu")  # fmt: skip
        sim = SimulatedCuda()
        with monkeypatch.context() as patch:
            patch.setattr(predict_module, "inference_device", lambda preference: CUDA)
            patch.setattr(
                torch.nn.Module, "to", lambda module, _device, s=sim: s.move_module(module)
            )
            gpu = {m: tmp_path / f"gpu-{checkpoint.parts[-3]}-{m}" for m in methods}
            with sim:
                predict_module.predict_methods(checkpoint=checkpoint, out_dirs=gpu,
                                               image_checkpoint=image_checkpoint,
                                               progress=False)  # fmt: skip
        assert sim.reports == [], sim.reports[:5]
        for method in methods:
            files = sorted((cpu[method] / "data").glob("*.txt"))
            assert files
            for f in files:
                assert (gpu[method] / "data" / f.name).read_text() == f.read_text(), method
            assert '"device": "cuda:0"' in (gpu[method] / "meta.json").read_text()
