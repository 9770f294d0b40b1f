"""``cod run --seeds N``: one run per seed, the claims judged on the mean, the spread reported."""

from __future__ import annotations

import json
import math
import re

import pytest
import torch
from hand_scores import prediction as _prediction
from hand_scores import run_scores as _run_scores

from cod_core.benchmark.claims import Verdict, kitti_verdicts
from cod_core.benchmark.combined import write_combined_report
from cod_core.benchmark.plan import CLASS_NAMES, RunSettings, make_plan
from cod_core.benchmark.scoring import ap_value, cp_value
from cod_core.benchmark.seed_summary import (
    SEEDS_FILE,
    check_seed_layout,
    claim_numbers,
    mean_of,
    mean_scores,
    mean_verdicts,
    spread,
    spread_table,
    training_seeds,
)
from cod_core.benchmark.side_by_side import run_labels
from cod_core.benchmark.stages import BenchmarkRun, SettingsMismatchError


def test_training_seeds_count_up_from_the_first():
    assert training_seeds(3, 2) == [3, 4]
    assert training_seeds(0, 1) == [0]
    with pytest.raises(ValueError, match="at least 1"):
        training_seeds(0, 0)


def test_mean_of_averages_numbers_and_keeps_the_shape():
    a = {"ap": [10.0, 20.0, None], "name": "cod-paper", "n": 2, "only_a": 1.0, "nested": {"x": 1}}
    b = {"ap": [30.0, 40.0, None], "name": "cod-paper", "n": 4, "nested": {"x": 2}}
    assert mean_of([a, b]) == {"ap": [20.0, 30.0, None], "name": "cod-paper", "n": 3.0,
                               "nested": {"x": 1.5}}  # fmt: skip
    # a number the devkit did not evaluate in one seed has no mean
    assert mean_of([{"v": 1.0}, {"v": None}]) == {"v": None}
    assert mean_of([[1.0, 2.0], [3.0]]) == [1.0, 2.0]  # unequal lists: not averaged
    # whatever the order of the seeds
    assert mean_of([{"a": 1.0}, None]) is None and mean_of([None, {"a": 1.0}]) is None


def test_spread_is_mean_sample_std_min_max():
    assert spread([1.0, 2.0, 3.0]) == {"mean": 2.0, "std": 1.0, "min": 1.0, "max": 3.0}
    assert spread([5.0])["std"] is None
    table = spread_table([0, 1, 2], ["x"], [[1.0, 2.0, 3.0]])
    assert table.columns == ("number", "seed 0", "seed 1", "seed 2", "mean", "std", "min–max")
    assert table.rows == (("x", "1.0", "2.0", "3.0", "2.0", "1.0", "1.0–3.0"),)
    # the mean column is what the claims read from the mean scores, when given
    table = spread_table([0, 1], ["x"], [[0.0, 80.0]], [0.0])
    assert table.rows[0][3] == "0.0"


def test_a_folder_holds_either_one_run_or_a_run_per_seed(tmp_path):
    single = tmp_path / "single"
    single.mkdir()
    (single / "run.json").write_text("{}")
    with pytest.raises(SettingsMismatchError, match=r"run\.json: holds a run of one seed"):
        check_seed_layout(single, [0, 1])
    check_seed_layout(single, [0])  # the run itself goes on

    multi = tmp_path / "multi"
    check_seed_layout(multi, [0, 1])
    assert json.loads((multi / SEEDS_FILE).read_text()) == {"seeds": [0, 1]}
    with pytest.raises(SettingsMismatchError, match="holds a --seeds N run"):
        check_seed_layout(multi, [0])
    left = tmp_path / "left"  # seed folders of a run whose seeds.json was lost
    (left / "seed-0").mkdir(parents=True)
    (left / "seed-0" / "run.json").write_text("{}")
    with pytest.raises(SettingsMismatchError):
        check_seed_layout(left, [0])


def test_runs_of_one_detector_are_named_by_seed_and_the_combined_title_says_mean(tmp_path):
    runs = [
        BenchmarkRun(
            plan=make_plan(RunSettings(detector="pointpillars", quick=True, seed=s)),
            root=tmp_path / f"seed-{s}",
        )
        for s in (0, 1)
    ]
    assert list(run_labels(runs).values()) == ["pointpillars-seed0", "pointpillars-seed1"]
    assert list(run_labels(runs[:1]).values()) == ["pointpillars"]
    scores = {"pointpillars": _run_scores(), "pillarnet": _run_scores()}
    reports = {d: tmp_path / d / "report.json" for d in scores}
    table, (md, js) = write_combined_report(tmp_path, scores, reports, seeds=2)
    assert table.title.endswith("mean over 2 seeds") and table.title in md.read_text()
    assert json.loads(js.read_text())["detectors"] == {d: str(p) for d, p in reports.items()}
    assert f"`{tmp_path / 'pillarnet' / 'report.md'}`" in md.read_text()
    assert "Training recipes" not in md.read_text()  # no recipe given: nothing to name
    recipes = {"pointpillars": {}, "pillarnet": {"optimization.lr": 0.0015}}
    _table, (md, _js) = write_combined_report(tmp_path, scores, reports, recipes=recipes)
    text = md.read_text()
    assert "## Training recipes" in text and "- pillarnet: optimization.lr = 0.0015" in text
    assert "- pointpillars: the engine's tiny config" in text
    assert "Training length" not in text  # no steps given: nothing to name
    same = {"pointpillars": 640, "pillarnet": 640}
    _table, (md, _js) = write_combined_report(tmp_path, scores, reports, steps=same)
    assert "Training length" not in md.read_text()  # trained alike: nothing to name
    lengths = {"pointpillars": 640, "pillarnet": 960}
    _table, (md, _js) = write_combined_report(tmp_path, scores, reports, steps=lengths)
    text = md.read_text()
    assert "## Training length" in text and "- pillarnet: 960 steps" in text
    assert "- pointpillars: 640 steps" in text


def test_claim_numbers_read_what_the_claims_read():
    scores = _run_scores(
        **{
            "cod-paper": _prediction(60.0, 75.0, 50.0),
            "projection-paper": _prediction(30.0, 76.0, 10.0),
            "matching-paper": _prediction(30.0, 76.0, 40.0),
            "cod-none": _prediction(62.0, 74.0, 60.0),
            "projection-none": _prediction(70.0, 76.5, 60.0),
        }
    )
    numbers = {label: get(scores) for label, get in claim_numbers("kitti")}
    verdicts = {v.key: v.numbers for v in kitti_verdicts(scores)}
    # the numbers the claims print are the ones read here
    assert "60.0" in verdicts["noisy_bbox_ratio"] and "30.0" in verdicts["noisy_bbox_ratio"]
    assert "40.0" in verdicts["noisy_cp"] and "76.5" in verdicts["joint_3d_gap"]
    assert numbers["paper noise: COD Bbox AP Car"] == 60.0
    assert numbers["paper noise: projection Bbox AP Car"] == 30.0
    assert numbers["paper noise: matching CP Cyclist"] == 40.0
    assert numbers["noise-free: projection Bbox AP Car"] == 70.0
    assert numbers["COD 3D AP Car (IoU 0.5)"] == 74.0
    assert numbers["detector alone 3D AP Car (IoU 0.5)"] == 76.5
    # each rule's margin, >= 0 where it holds
    assert numbers["margin: paper noise, COD - 1.5 x projection Bbox AP Car"] == 15.0
    assert numbers["margin: paper noise, COD - matching CP Cyclist"] == 10.0
    assert numbers["margin: noise-free, COD - projection Bbox AP Car + 10"] == 2.0
    assert numbers["margin: COD - alone 3D AP Car + 3"] == 0.5
    assert numbers["margin: floor, COD Bbox AP Car - 60"] == 2.0
    assert numbers["margin: floor, COD 3D AP Car - 70"] == 4.0
    assert len(numbers) == 6 + 2 * len(CLASS_NAMES) + 5 + len(CLASS_NAMES)
    dair = {label for label, _get in claim_numbers("dair-v2x-i")}
    assert "projection Bbox AP Car" in dair and f"matching CP {CLASS_NAMES[0]}" in dair


@pytest.mark.parametrize(
    "cod_paper, proj_paper, cp_cod, cp_match, cod_clean, proj_clean, cod3d, alone3d",
    [
        (60.0, 40.0, 50.0, 49.9, 62.0, 71.9, 74.0, 76.9),  # every rule holds, narrowly
        (60.0, 40.1, 50.0, 50.1, 59.9, 70.0, 69.9, 73.0),  # every rule fails, narrowly
        (45.0, 30.0, 20.0, 20.0, 60.0, 70.0, 70.0, 73.0),  # every rule on its boundary
    ],
)
def test_a_margin_is_negative_exactly_where_its_claim_fails(
    cod_paper, proj_paper, cp_cod, cp_match, cod_clean, proj_clean, cod3d, alone3d
):
    scores = _run_scores(
        **{
            "cod-paper": _prediction(cod_paper, 0.0, cp_cod),
            "projection-paper": _prediction(proj_paper, 0.0, 0.0),
            "matching-paper": _prediction(0.0, 0.0, cp_match),
            "cod-none": _prediction(cod_clean, cod3d, 0.0),
            "projection-none": _prediction(proj_clean, alone3d, 0.0),
        }
    )
    margins = [get(scores) for label, get in claim_numbers("kitti") if label.startswith("margin")]
    ratio, *cp, clean, joint, floor_bbox, floor_3d = margins
    held = {v.key: v.passed for v in kitti_verdicts(scores)}
    assert held == {
        "noisy_bbox_ratio": ratio >= -1e-9,
        "noisy_cp": min(cp) >= 0,
        "clean_bbox_gap": clean >= -1e-9,
        "joint_3d_gap": joint >= -1e-9,
        "floor_bbox": floor_bbox >= 0,
        "floor_3d": floor_3d >= 0,
    }


def test_the_claims_are_judged_on_the_mean_and_name_the_seeds_that_fail():
    # seed 0: COD 60 vs projection 45 under noise (x1.33, FAIL); seed 1: 60 vs 30 (x2, PASS);
    # their mean 60 vs 37.5 is x1.6: the claim holds on the mean and in one of the two seeds
    seed0 = _run_scores(**{"cod-paper": _prediction(60.0, 0, 0),
                           "projection-paper": _prediction(45.0, 0, 0)})  # fmt: skip
    seed1 = _run_scores(**{"cod-paper": _prediction(60.0, 0, 0),
                           "projection-paper": _prediction(30.0, 0, 0)})  # fmt: skip
    mean = mean_scores([seed0, seed1])
    assert ap_value(mean["projection-paper"], "Car", "bbox") == 37.5
    assert cp_value(mean["cod-none"], "Car") == 0.0
    per_seed = [kitti_verdicts(seed0), kitti_verdicts(seed1)]
    verdicts = {v.key: v for v in mean_verdicts([0, 1], kitti_verdicts(mean), per_seed)}
    ratio = verdicts["noisy_bbox_ratio"]
    assert ratio.passed and "x1.60" in ratio.numbers
    assert ratio.numbers.endswith("holds in 1 of 2 seeds (fails in seed 0)")
    assert "[mean over 2 seeds]" in ratio.statement
    floor = verdicts["floor_bbox"]  # COD's noise-free Bbox AP 0 in both seeds
    assert not floor.passed and floor.numbers.endswith("holds in 0 of 2 seeds (fails in seed 0, 1)")


def test_a_claim_that_holds_in_every_seed_says_so():
    v = Verdict(key="k", kind="claim", statement="s", numbers="1 >= 0", passed=True)
    (out,) = mean_verdicts([4, 5, 6], [v], [[v], [v], [v]])
    assert out.numbers == "1 >= 0; holds in 3 of 3 seeds" and out.passed


def test_micro_run_under_two_seeds(micro_run, tmp_path, monkeypatch):
    from cod_core.benchmark import plan as plan_module

    # a recipe for the micro run's detector, so the summary has one to name
    monkeypatch.setattr(plan_module, "TINY_RECIPES", {"pointpillars": {"optimization.lr": 0.002}})
    out = tmp_path / "seeds"
    result = micro_run("--detector", "pointpillars", "--seeds", "2", "--out", str(out))
    assert result.exit_code == 0, result.output
    runs = {s: json.loads((out / f"seed-{s}" / "report.json").read_text()) for s in (0, 1)}
    for seed in runs:
        assert (out / f"seed-{seed}" / "report.md").is_file()
        assert f"seed {seed} (training" in (out / f"seed-{seed}" / "report.md").read_text()
    # every model trained under each seed in its own folder, with different weights
    for model in ("cod", "image", "lidar"):
        a, b = (
            torch.load(out / f"seed-{s}" / "train" / model / "checkpoints" / "last.pt",
                       map_location="cpu", weights_only=False)["model"]
            for s in (0, 1)
        )  # fmt: skip
        assert a.keys() == b.keys()
        assert any(not torch.equal(a[k], b[k]) for k in a if a[k].is_floating_point()), model

    summary = json.loads((out / "report.json").read_text())
    assert summary["seeds"] == [0, 1]
    assert summary["runs"] == {str(s): str(out / f"seed-{s}" / "report.json") for s in (0, 1)}
    tables = summary["tables"]
    # the run's score tables, on the mean scores (the branch-weight diagnostic stays per seed)
    assert set(runs[0]["tables"]) - {"branch_weights"} <= set(tables)
    assert {"seed_spread", "seed_verdicts"} <= set(tables)

    # the mean table's cells are the mean of the seeds' scores
    mean = summary["mean_scores"]
    for name in runs[0]["scores"]:
        per_seed = [ap_value(r["scores"][name], "Car", "bbox") for r in runs.values()]
        expected = None if None in per_seed else sum(per_seed) / 2
        got = ap_value(mean[name], "Car", "bbox")
        assert got == expected or math.isclose(got, expected), name

    # the spread table quotes each seed's own number
    spread_rows = {row[0]: row for row in tables["seed_spread"]["rows"]}
    row = spread_rows["noise-free: COD Bbox AP Car"]
    for column, seed in ((1, 0), (2, 1)):
        value = ap_value(runs[seed]["scores"]["cod-none"], "Car", "bbox") or 0.0
        assert row[column] == f"{value:.1f}"

    # every seed's verdicts, and the verdicts on the mean naming how many seeds they hold in
    verdict_rows = tables["seed_verdicts"]["rows"]
    assert len(verdict_rows) == len(summary["claims"]) == len(runs[0]["claims"])
    for i, claim in enumerate(summary["claims"]):
        assert verdict_rows[i][1:3] == [runs[0]["claims"][i]["verdict"],
                                       runs[1]["claims"][i]["verdict"]]  # fmt: skip
        held = [runs[s]["claims"][i]["verdict"] for s in (0, 1)].count("PASS")
        assert f"holds in {held} of 2 seeds" in claim["numbers"]
    for row in tables["cp_counts"]["rows"]:  # mean counts: whole or one decimal
        for cell in row[2:]:
            assert all(re.fullmatch(r"\d+(\.\d)?", part) for part in cell.split("/")), cell
    assert summary["benchmark"] is False and "NOT the benchmark" in summary["note"]
    markdown = (out / "report.md").read_text()
    assert "NOT the benchmark" in markdown and "## Per seed" in markdown
    assert "Training recipe of every model: optimization.lr = 0.002." in markdown
    assert markdown.count("in one pool with pointpillars-seed0, pointpillars-seed1") == 2
    assert "mean over 2 seeds" in result.output
    assert "one seed:" not in result.output
    assert str(out / "report.md") in result.output

    # a second call finds both runs done and trains nothing
    stamps = {p: p.stat().st_mtime_ns for p in out.glob("seed-*/train/*/checkpoints/last.pt")}
    again = micro_run("--detector", "pointpillars", "--seeds", "2", "--out", str(out))
    assert again.exit_code == 0, again.output
    assert again.output.count("train: done before") == 2
    assert {p: p.stat().st_mtime_ns for p in stamps} == stamps
    assert json.loads((out / "report.json").read_text())["tables"] == tables

    # a run of one seed into the same folder is refused in one line, before any work
    single = micro_run("--detector", "pointpillars", "--out", str(out))
    assert single.exit_code == 1
    assert single.output.strip().splitlines() == [
        f"error: {out}: holds a --seeds N run (seed-*/ folders); pass --seeds again or use "
        "another --out"
    ]
