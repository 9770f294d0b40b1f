"""``cod run --detector all``: one pool of trainings over the detectors, the separate RT-DETR
trained once and copied into every run whose config is the same (a detector's recipe or its
length in plan.TINY_EPOCHS can make it another training), and the combined CP table (paper
Table V)."""

from __future__ import annotations

import json

import torch

from cod_core.benchmark import plan as plan_module
from cod_core.benchmark.plan import RunSettings, make_plan
from cod_core.benchmark.side_by_side import training_key
from cod_core.benchmark.stages import BenchmarkRun

DETECTORS = ("pointpillars", "pillarnet")  # two of the four keep the test short


def _marker(run_dir, name):
    return json.loads((run_dir / "stages" / f"{name}.json").read_text())


def test_all_pools_trainings_and_trains_the_image_detector_once(micro_run, tmp_path, monkeypatch):
    monkeypatch.setattr(plan_module, "BUILTIN_DETECTORS", DETECTORS)
    # the pool's sharing, with no detector's recipe in the way (a recipe that reaches the
    # image training makes it another training: see the next test)
    monkeypatch.setattr(plan_module, "TINY_RECIPES", {})
    out = tmp_path / "all"
    result = micro_run("--detector", "all", "--out", str(out))
    assert result.exit_code == 0, result.output

    first, second = (out / d for d in DETECTORS)
    assert "trained_in" not in _marker(first, "train.image")
    adopted = _marker(second, "train.image")
    assert adopted["trained_in"] == str(first / "train" / "image")
    copy = second / "train" / "image" / "checkpoints" / "last.pt"
    assert adopted["last_checkpoint"] == str(copy)
    assert copy.read_bytes() == (first / "train" / "image" / "checkpoints" / "last.pt").read_bytes()
    assert not (second / "train" / "image" / "log.jsonl").exists()  # never trained there
    for d in (first, second):
        assert _marker(d, "train")["pooled_with"] == list(DETECTORS)
        for name in ("cod", "lidar"):  # each detector's own models trained in its own folder
            assert (d / "train" / name / "log.jsonl").is_file()
        assert (d / "report.json").is_file()
    report = (second / "report.md").read_text()
    assert f"(trained once, in `{first / 'train' / 'image'}`)" in report
    assert "as one pool" in report

    combined = json.loads((out / "report.json").read_text())
    assert set(combined["detectors"]) == set(DETECTORS)
    (cp,) = combined["tables"].values()
    assert {row[0] for row in cp["rows"]} >= set(DETECTORS)
    assert (out / "report.md").is_file()

    assert "done before" not in result.output  # every stage of every run ran in this call
    stamps = {p: p.stat().st_mtime_ns for p in out.glob("*/train/*/checkpoints/last.pt")}
    assert len(stamps) == 3 * len(DETECTORS)

    # a second call finds every stage done and trains nothing
    again = micro_run("--detector", "all", "--out", str(out))
    assert again.exit_code == 0, again.output
    assert again.output.count("train: done before") == len(DETECTORS)
    assert "one pool" not in again.output
    assert {p: p.stat().st_mtime_ns for p in stamps} == stamps


def test_only_the_image_training_is_shared_and_it_does_not_depend_on_the_detector(
    tmp_path, monkeypatch
):
    """The premise of the pool: a bare RT-DETR trained under two detectors' run configs has the
    same weights (the config differs only in the ignored ``model.detector``); a detector whose
    recipe reaches its RT-DETR (PillarNet's learning rate) gets an RT-DETR of its own."""
    from cod_core.engine import train

    with_recipes = [make_plan(RunSettings(detector=name, quick=True)) for name in DETECTORS]
    assert with_recipes[1].recipe and not with_recipes[0].recipe
    own = [
        BenchmarkRun(plan=plan, root=tmp_path / "own" / plan.settings.detector)
        for plan in with_recipes
    ]
    fake = {"dataset": "kitti", "root": str(tmp_path)}
    own_keys = [training_key(run, run.plan.training("image"), fake) for run in own]
    assert own_keys[0] != own_keys[1]

    monkeypatch.setattr(plan_module, "TINY_RECIPES", {})
    runs = [
        BenchmarkRun(plan=make_plan(RunSettings(detector=name, quick=True)), root=tmp_path / name)
        for name in DETECTORS
    ]
    runs[0].root.mkdir()
    runs[0].check_settings()
    data = runs[0].stage_data()
    keys = {
        name: [training_key(run, run.plan.training(name), data) for run in runs]
        for name in ("cod", "lidar", "image")
    }
    assert keys["image"][0] == keys["image"][1]
    assert keys["cod"][0] != keys["cod"][1] and keys["lidar"][0] != keys["lidar"][1]

    weights = []
    for run in runs:
        config = run.training_config(run.plan.training("image"), data)
        config["optimization"]["max_steps"] = 2
        assert config["model"]["detector"] == run.plan.settings.detector
        result = train(config, out_dir=run.training_dir("image"), progress=False)
        weights.append(torch.load(result.last_checkpoint, weights_only=False)["model"])
    assert weights[0].keys() == weights[1].keys()
    assert all(torch.equal(weights[0][k], weights[1][k]) for k in weights[0])


def _fake_finished_training(run, name, payload: bytes):
    checkpoint = run.checkpoint(name)
    checkpoint.parent.mkdir(parents=True)
    checkpoint.write_bytes(payload)
    marker = run.dir.marker_path(f"train.{name}")
    marker.parent.mkdir(parents=True, exist_ok=True)
    marker.write_text(json.dumps({"seconds": 1.0, "steps": 2, "last_checkpoint": str(checkpoint)}))


def test_a_finished_training_is_the_source_and_a_copy_names_its_origin(tmp_path, monkeypatch):
    """The run that has the training finished lends it (not simply the first run); a copy
    replaces whatever the adopting folder held, and a copy of a copy names the folder where the
    weights were trained."""
    import hashlib

    monkeypatch.setattr(plan_module, "TINY_RECIPES", {})  # the lending, with one RT-DETR for all

    from cod_core.benchmark.side_by_side import _sources, _training_keys, adopt_training

    names = ("pointpillars", "pillarnet", "second")
    runs = [
        BenchmarkRun(plan=make_plan(RunSettings(detector=n, quick=True)), root=tmp_path / n)
        for n in names
    ]
    data = {run.root: {"dataset": "kitti", "root": str(tmp_path / "data")} for run in runs}
    image = runs[0].plan.training("image")
    key = training_key(runs[0], image, data[runs[0].root])
    assert (
        _sources(runs, _training_keys(runs, data))[key] is runs[0]
    )  # nothing finished: the first trains it

    _fake_finished_training(runs[1], "image", b"weights trained in pillarnet")
    assert _sources(runs, _training_keys(runs, data))[key] is runs[1]

    stale = runs[0].training_dir("image") / "log.jsonl"
    stale.parent.mkdir(parents=True)
    stale.write_text("an unfinished training of its own\n")
    adopt_training(runs[0], image, runs[1])
    adopt_training(runs[2], image, runs[0])  # a copy of the copy
    origin = str(runs[1].training_dir("image"))
    for run in (runs[0], runs[2]):
        marker = json.loads(run.dir.marker_path("train.image").read_text())
        copy = run.checkpoint("image")
        assert copy.read_bytes() == b"weights trained in pillarnet"
        assert marker["trained_in"] == origin and marker["last_checkpoint"] == str(copy)
        assert marker["checkpoint_sha256"] == hashlib.sha256(copy.read_bytes()).hexdigest()
    assert not stale.exists()
