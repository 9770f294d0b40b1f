"""The predict stage's passes: which predictions share one pass over the validation frames,
and the claim files that hand each pass to exactly one worker."""

from __future__ import annotations

from cod_core.benchmark.jobs import claim
from cod_core.benchmark.plan import NOISE_SETTINGS, RunSettings, make_plan
from cod_core.benchmark.stages import BenchmarkRun


def _groups(tmp_path, *, trainable: bool = True, **settings) -> list[dict]:
    plan = make_plan(RunSettings(detector="pillarnet", **settings), detector_trainable=trainable)
    return BenchmarkRun(plan=plan, root=tmp_path).prediction_groups()


def _passes(groups: list[dict]) -> list[tuple[str, str, list[str]]]:
    return [
        (g["checkpoint"].split("/")[-3], g["calib_noise"], [o["method"] for o in g["outputs"]])
        for g in groups
    ]


def test_default_plan_shares_the_3d_pass_of_each_checkpoint_and_noise(tmp_path):
    groups = _groups(tmp_path)
    passes = _passes(groups)
    assert len(passes) == 2 * len(NOISE_SETTINGS)  # 13 predictions in 8 passes
    for noise in NOISE_SETTINGS:
        assert ("lidar", noise, ["projection", "matching"]) in passes
        cod = ["cod", "projection"] if noise == "none" else ["cod"]  # + the 3D branch alone
        assert ("cod", noise, cod) in passes
    outputs = [o["out_dir"].split("/")[-1] for g in groups for o in g["outputs"]]
    assert sorted(outputs) == sorted(
        [f"{m}-{n}" for n in NOISE_SETTINGS for m in ("projection", "matching", "cod")]
        + ["cod3d-none"]
    )
    matching = [g for g in groups if any(o["method"] == "matching" for o in g["outputs"])]
    assert all(g["image_checkpoint"].endswith("train/image/checkpoints/last.pt") for g in matching)


def test_finished_predictions_leave_their_pass(tmp_path):
    run = BenchmarkRun(plan=make_plan(RunSettings(detector="pillarnet")), root=tmp_path)
    run.dir.marker_path("predict.matching-paper").parent.mkdir(parents=True)
    run.dir.marker_path("predict.matching-paper").write_text("{}")
    passes = _passes(run.prediction_groups())
    assert ("lidar", "paper", ["projection"]) in passes
    assert all("matching-paper" not in str(p) for p in passes)


def test_cod_and_matching_never_share_a_pass(tmp_path):
    # a detector without parameters: the baselines use COD's checkpoint too
    passes = _passes(_groups(tmp_path, trainable=False))
    for noise in NOISE_SETTINGS:
        same = [methods for ckpt, n, methods in passes if ckpt == "cod" and n == noise]
        assert ["matching"] in same or any("matching" in m and "cod" not in m for m in same)
        assert not any({"cod", "matching"} <= set(m) for m in same)


def test_the_shared_image_head_matching_is_a_pass_of_its_own(tmp_path):
    groups = _groups(tmp_path, shared_image_head=True)
    shared = [g for g in groups if g["shared_image_head"]]
    assert [o["method"] for g in shared for o in g["outputs"]] == ["matching"] * len(NOISE_SETTINGS)
    assert all(g["image_checkpoint"].endswith("train/cod/checkpoints/last.pt") for g in shared)


def test_a_pass_is_claimed_once(tmp_path):
    assert claim(tmp_path / "claims", "cod-none")
    assert not claim(tmp_path / "claims", "cod-none")
    assert claim(tmp_path / "claims", "lidar-none")
