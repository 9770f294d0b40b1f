"""The evaluators' gather seam (issue 12): ``state()`` on every rank, ``merge(states)`` on
rank 0 — what ``torch.distributed.all_gather_object`` carries — equals one evaluator that
saw every frame. Shown on the devkit fixture (300 real-format frames)."""

from __future__ import annotations

import pickle
from pathlib import Path

import pytest

from cod_eval import CPEvaluator, KittiEvaluator, evaluate_cp, evaluate_kitti
from cod_eval.kitti_dirs import load_kitti_dirs


@pytest.fixture(scope="module")
def fixture_frames(shared_dir: Path):
    root = shared_dir / "fixtures" / "kitti_eval"
    return root, load_kitti_dirs(root / "label_2", root / "results")


def _ranks(evaluator_type, settings, frames, world_size: int, pad: bool):
    """Evaluators fed as a distributed sampler feeds ranks: interleaved, padded by repeats."""
    gt, dt = frames.gt, frames.dt
    index = list(range(len(gt)))
    if pad:  # repeated frames, as DistributedSampler pads the last round
        index += index[: world_size - 1]
    ranks = [evaluator_type(**settings) for _ in range(world_size)]
    for k, i in enumerate(index):
        ranks[k % world_size].process(gt[i], dt[i])
    return ranks


@pytest.mark.parametrize(("world_size", "pad"), [(2, False), (3, True)])
def test_merged_kitti_states_equal_the_whole(fixture_frames, world_size: int, pad: bool) -> None:
    root, frames = fixture_frames
    settings = {"classes": ("Car", "Pedestrian", "Cyclist")}
    ranks = _ranks(KittiEvaluator, settings, frames, world_size, pad)
    states = [pickle.loads(pickle.dumps(r.state())) for r in ranks]  # as all_gather_object
    rank0 = ranks[0]
    rank0.merge(states)  # its own state is among them
    assert len(rank0) == len(frames.gt)
    whole = evaluate_kitti(root / "label_2", root / "results")
    assert rank0.evaluate().to_dict()["kitti"] == whole.to_dict()["kitti"]
    assert rank0.evaluate().ap["Car"]["3d"].r40[1] > 0


def test_merged_cp_states_equal_the_whole(fixture_frames) -> None:
    root, frames = fixture_frames
    ranks = _ranks(CPEvaluator, {"iou_3d": 0.7}, frames, 2, pad=True)
    fresh = CPEvaluator(iou_3d=0.7)
    fresh.merge(pickle.loads(pickle.dumps([r.state() for r in ranks])))
    whole = evaluate_cp(root / "label_2", root / "results", iou_3d=0.7)
    assert fresh.evaluate().to_dict()["cp"] == whole.to_dict()["cp"]


def test_merge_refuses_other_settings_or_evaluators(fixture_frames) -> None:
    _, frames = fixture_frames
    one = KittiEvaluator(metrics=["bbox"])
    one.process(frames.gt[0], frames.dt[0])
    with pytest.raises(ValueError, match="cannot merge the state of a KittiEvaluator"):
        KittiEvaluator(metrics=["3d"]).merge([one.state()])
    with pytest.raises(ValueError, match="into a CPEvaluator"):
        CPEvaluator().merge([one.state()])


def test_cod_eval_evaluate_does_not_import_torch() -> None:
    import subprocess
    import sys

    code = "import cod_eval.evaluate, sys; print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
