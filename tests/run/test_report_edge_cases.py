"""Edge cases of the report: claims whose compared numbers are all 0 are UNTESTED (not PASS),
and a class without ground truth is n/a in the tables and the CP claim, left out of the means."""

from __future__ import annotations

from hand_scores import prediction as _scores
from hand_scores import run_scores as _run

from cod_core.benchmark.claims import Verdict, dair_verdicts, kitti_verdicts
from cod_core.benchmark.plan import CLASS_NAMES
from cod_core.benchmark.seed_summary import claim_numbers, mean_verdicts, spread_table


def _verdicts(scores) -> dict:
    return {v.key: v for v in kitti_verdicts(scores)}


def _realistic() -> dict:
    return _run(
        **{
            "cod-paper": _scores(60.0, 75.0, 50.0),
            "projection-paper": _scores(30.0, 76.0, 10.0),
            "matching-paper": _scores(40.0, 76.0, 45.0),
            "cod-none": _scores(62.0, 74.0, 60.0),
            "projection-none": _scores(65.0, 76.0, 60.0),
        }
    )


def _with_gt(prediction: dict, **gt: int) -> dict:
    """The prediction with cod-eval's ground-truth counts per class (default 10)."""
    cp = {c: {**prediction["cp"]["cp"][c], "gt": gt.get(c, 10)} for c in CLASS_NAMES}
    return {**prediction, "cp": {"cp": cp}}


def test_a_run_that_detects_nothing_passes_no_claim():
    verdicts = _verdicts(_run())  # every AP and CP 0
    claims = {k: v for k, v in verdicts.items() if v.kind == "claim"}
    assert {k: v.label for k, v in claims.items()} == dict.fromkeys(claims, "UNTESTED")
    assert not any(v.passed for v in claims.values())
    assert "nothing detected" in claims["noisy_bbox_ratio"].untested
    assert "UNTESTED: nothing detected" in claims["clean_bbox_gap"].shown_numbers
    # the floors compare with a fixed number: FAIL, as before
    assert verdicts["floor_bbox"].label == "FAIL" and verdicts["floor_3d"].label == "FAIL"
    dair = dair_verdicts(_run())
    assert [v.label for v in dair] == ["UNTESTED", "UNTESTED"]


def test_the_ratio_rule_has_no_hidden_condition_and_its_margin_agrees():
    # COD 0 vs projection 0: the rule "COD >= 1.5 x projection" holds (0 >= 0) but tests nothing
    scores = _realistic()
    scores["cod-paper"] = _scores(0.0, 75.0, 50.0)
    scores["projection-paper"] = _scores(0.0, 76.0, 10.0)
    ratio = _verdicts(scores)["noisy_bbox_ratio"]
    assert ratio.label == "UNTESTED" and not ratio.failed
    margin = dict(claim_numbers("kitti"))["margin: paper noise, COD - 1.5 x projection Bbox AP Car"]
    assert margin(scores) is None  # n/a, not 0.0 beside the verdict
    # COD above 0 against a projection of 0: the rule holds, as its margin says
    scores["cod-paper"] = _scores(5.0, 75.0, 50.0)
    assert _verdicts(scores)["noisy_bbox_ratio"].label == "PASS" and margin(scores) == 5.0


def test_realistic_numbers_keep_their_verdicts():
    verdicts = _verdicts(_realistic())
    assert {k: v.label for k, v in verdicts.items()} == {
        "noisy_bbox_ratio": "PASS",
        "noisy_cp": "PASS",
        "clean_bbox_gap": "PASS",
        "joint_3d_gap": "PASS",
        "floor_bbox": "PASS",
        "floor_3d": "PASS",
    }
    bad = _realistic()
    bad["projection-paper"] = _scores(41.0, 76.0, 10.0)
    bad["matching-paper"] = _scores(40.0, 76.0, 51.0)
    bad["projection-none"] = _scores(80.0, 80.0, 60.0)
    bad["cod-none"] = _scores(0.0, 0.0, 60.0)  # COD finds nothing, the detector alone does
    verdicts = _verdicts(bad)
    assert {k: v.label for k, v in verdicts.items()} == dict.fromkeys(verdicts, "FAIL")
    # partly zero: COD 0 noise-free against projection 5 holds the 10-point allowance
    partly = _realistic()
    partly["cod-none"] = _scores(0.0, 74.0, 60.0)
    partly["projection-none"] = _scores(5.0, 76.0, 60.0)
    assert _verdicts(partly)["clean_bbox_gap"].label == "PASS"


def test_cp_claim_of_zero_everywhere_is_untested_and_partly_zero_is_judged_on_the_rest():
    scores = _realistic()
    scores["cod-paper"] = _scores(60.0, 75.0, 0.0)
    scores["matching-paper"] = _scores(40.0, 76.0, 0.0)
    cp = _verdicts(scores)["noisy_cp"]
    assert cp.label == "UNTESTED" and "every class is untested" in cp.untested
    # Car tested, Pedestrian and Cyclist 0 vs 0: the verdict is Car's
    for cod_car, label in ((50.0, "PASS"), (40.0, "FAIL")):
        scores["cod-paper"]["cp"]["cp"]["Car"] = {"cp": cod_car}
        scores["matching-paper"]["cp"]["cp"]["Car"] = {"cp": 45.0}
        cp = _verdicts(scores)["noisy_cp"]
        assert cp.label == label and cp.numbers.count("(untested: neither method finds one)") == 2


def test_a_class_without_ground_truth_is_na_in_the_cp_claim():
    scores = _realistic()
    scores["cod-paper"] = _with_gt(_scores(60.0, 75.0, 50.0), Cyclist=0)
    scores["matching-paper"] = _with_gt(_scores(40.0, 76.0, 45.0), Cyclist=0)
    cp = _verdicts(scores)["noisy_cp"]
    assert cp.label == "PASS"
    assert "Cyclist n/a vs n/a (untested: no ground-truth Cyclist objects" in cp.numbers
    assert "Car 50.0 vs 45.0" in cp.numbers
    numbers = dict(claim_numbers("kitti"))
    assert numbers["paper noise: COD CP Cyclist"](scores) is None
    assert numbers["margin: paper noise, COD - matching CP Cyclist"](scores) is None
    assert numbers["margin: paper noise, COD - matching CP Car"](scores) == 5.0


def test_seed_summary_names_untested_seeds_and_shows_na_margins():
    zero, good = _run(), _realistic()
    per_seed = [kitti_verdicts(zero), kitti_verdicts(good)]
    on_mean = kitti_verdicts(good)
    out = {v.key: v for v in mean_verdicts([0, 1], on_mean, per_seed)}
    assert out["noisy_bbox_ratio"].numbers.endswith("holds in 1 of 2 seeds (untested in seed 0)")
    numbers = claim_numbers("kitti")
    values = [[get(s) for s in (zero, good)] for _label, get in numbers]
    table = spread_table([0, 1], [label for label, _ in numbers], values)
    row = next(r for r in table.rows if r[0].startswith("margin: paper noise, COD - 1.5"))
    assert row[1] == "n/a" and row[2] == "15.0"
    v = Verdict(key="k", kind="claim", statement="s", numbers="0 vs 0", passed=False, untested="x")
    assert Verdict.from_dict(v.to_dict()) == v and v.to_dict()["verdict"] == "UNTESTED"


def test_the_report_shows_untested_with_its_reason_and_no_3d_hint():
    from hand_scores import printed

    from cod_core.benchmark.plan import RunSettings, make_plan
    from cod_core.benchmark.report import claims_markdown, joint_3d_hint

    plan = make_plan(RunSettings(detector="pointpillars"))
    verdicts = kitti_verdicts(_run())
    lines = claims_markdown(plan, verdicts)
    assert lines[0].startswith("- **UNTESTED** (claim) under paper noise")
    assert "(UNTESTED: nothing detected: COD and projection both have Car Bbox AP 0.0" in lines[0]
    assert any(
        line.startswith("UNTESTED: the numbers a claim compares are all 0") for line in lines
    )
    assert joint_3d_hint(plan, verdicts) is None  # untested is not failed
    assert "[UNTESTED] claim: COD's 3D AP" in printed(plan, verdicts)


def _no_cyclist_run() -> dict:
    base = _realistic()
    return {name: _with_gt(s, Cyclist=0) for name, s in base.items()}


def test_a_class_without_ground_truth_is_na_in_the_tables_and_out_of_the_means():
    from cod_core.benchmark.plan import RunSettings, make_plan
    from cod_core.benchmark.tables import combined_cp_table, cp_table, noise_table

    plan = make_plan(RunSettings(detector="pointpillars"))
    scores = _no_cyclist_run()
    for name in scores:  # a Pedestrian AP to average with Car's, a Cyclist AP cod-eval wrote 0
        for overlaps in ("kitti_strict", "kitti_loose"):
            scores[name][overlaps]["kitti"]["Pedestrian"]["bbox"]["R40"] = [0.0, 20.0, 0.0]
            scores[name][overlaps]["mAP"] = {"bbox": {"R40": [0.0, -99.0, 0.0]}}
    cp = cp_table(plan, scores)
    cod_paper = next(r for r in cp.rows if r[0] == "paper" or r[1] == "COD")
    assert cod_paper[cp.columns.index("Cyc.")] == "n/a"
    assert cod_paper[cp.columns.index("mean")] == "60.0"  # Car and Ped. only, not (60+60+0)/3
    assert "no ground-truth Cyclist objects" in cp.caption and "left out of the mean" in cp.caption
    noise = noise_table(plan, scores)
    row = noise.rows[0]
    assert row[noise.columns.index("Cyc.")] == "n/a"
    assert row[noise.columns.index("mAP")] == fmt_mean(65.0, 20.0)  # projection, noise-free
    assert "left out of the mAP" in noise.caption
    combined = combined_cp_table({"pointpillars": scores})
    assert "n/a" in combined.rows[0] and "no ground-truth Cyclist" in combined.caption


def fmt_mean(*values: float) -> str:
    return f"{sum(values) / len(values):.1f}"


def test_tables_of_a_run_with_ground_truth_everywhere_are_unchanged():
    from cod_core.benchmark.plan import RunSettings, make_plan
    from cod_core.benchmark.tables import cp_table

    plan = make_plan(RunSettings(detector="pointpillars"))
    scores = {name: _with_gt(s) for name, s in _realistic().items()}
    cp = cp_table(plan, scores)
    assert "n/a" not in str(cp.rows) and "n/a" not in cp.caption
    cod_paper = cp.rows[[r[1] for r in cp.rows].index("COD", 2)]
    assert cod_paper[-1] == "50.0"


def _car_frame(frame_id: str, *, score: bool):
    import numpy as np

    from cod_eval import KittiObjects

    extra = {"score": np.array([0.9])} if score else {
        "truncation": np.zeros(1), "occlusion": np.zeros(1, np.int64)}  # fmt: skip
    return KittiObjects(
        frame_id=frame_id,
        names=np.array(["Car"]),
        alpha=np.zeros(1),
        bbox=np.array([[100.0, 150.0, 300.0, 250.0]]),
        dimensions=np.array([[1.5, 1.6, 3.9]]),
        location=np.array([[0.0, 1.6, 15.0]]),
        rotation_y=np.zeros(1),
        **extra,
    )


def test_a_plot_of_a_class_without_ground_truth_says_so_and_draws_no_flat_curve(
    tmp_path, monkeypatch
):
    import matplotlib.axes

    from cod_core.benchmark.plan import NOISE_SETTINGS
    from cod_core.benchmark.plots import write_pr_plots
    from cod_core.benchmark.scoring import PredictionScores
    from cod_eval import class_confusion, evaluate_cp_frames, evaluate_kitti_frames

    gt, dt = [_car_frame("000000", score=False)], [_car_frame("000000", score=True)]
    kitti = {o: evaluate_kitti_frames(gt, dt, classes=CLASS_NAMES, overlaps=o)
             for o in ("strict", "loose")}  # fmt: skip
    one = PredictionScores(strict=kitti["strict"], loose=kitti["loose"],
                           cp=evaluate_cp_frames(gt, dt, classes=CLASS_NAMES),
                           confusion=class_confusion(gt, dt, classes=CLASS_NAMES))  # fmt: skip
    scores = {f"{m}-{n}": one for m in ("cod", "projection") for n in NOISE_SETTINGS}
    texts, lines = [], []
    real_text, real_plot = matplotlib.axes.Axes.text, matplotlib.axes.Axes.plot
    monkeypatch.setattr(
        matplotlib.axes.Axes,
        "text",
        lambda self, *a, **k: texts.append(a[2]) or real_text(self, *a, **k),
    )
    monkeypatch.setattr(matplotlib.axes.Axes, "plot",
                        lambda self, *a, **k: lines.append(k.get("label")) or real_plot(self, *a, **k))  # fmt: skip
    methods = [("projection", "projection"), ("cod", "COD")]
    written = write_pr_plots(scores, tmp_path, bbox_methods=methods, ap3d_methods=methods)
    assert len(written) == 2 * len(CLASS_NAMES)
    # Car has ground truth: its 3 panels draw both curves; Pedestrian and Cyclist: a note each
    assert len(lines) == 3 * 2 and all(label.startswith(("projection", "COD")) for label in lines)
    assert sum("no ground-truth Pedestrian" in t for t in texts) == 3
    assert sum("no ground-truth Cyclist" in t for t in texts) == 3
    assert not any("Car" in t for t in texts)


def _with_difficulty_counts(prediction: dict, **counts: list[int]) -> dict:
    """The prediction with cod-eval's per-difficulty ground-truth counts (default 5 each)."""
    strict = prediction["kitti_strict"]
    settings = {"ground_truth": {c: counts.get(c, [5, 5, 5]) for c in CLASS_NAMES}}
    return {**prediction, "kitti_strict": {**strict, "settings": settings}}


def test_a_difficulty_without_ground_truth_is_na_and_out_of_that_mean():
    """Cyclists only at hard (too small for easy and moderate): cod-eval's 0 at easy and moderate
    is n/a, the mAP there averages Car and Pedestrian only, and the caption names the cells."""
    from cod_core.benchmark.plan import RunSettings, make_plan
    from cod_core.benchmark.tables import accuracy_tables, noise_table

    plan = make_plan(RunSettings(detector="pointpillars"))
    scores = {
        name: _with_difficulty_counts(_with_gt(s), Cyclist=[0, 0, 4])
        for name, s in _realistic().items()
    }
    for s in scores.values():
        kitti = s["kitti_strict"]
        kitti["kitti"]["Pedestrian"]["bbox"]["R40"] = [30.0, 20.0, 10.0]
        kitti["kitti"]["Cyclist"]["bbox"]["R40"] = [0.0, 0.0, 40.0]
        for overlaps in ("kitti_strict", "kitti_loose"):  # cod-eval's mAP: not what is shown
            s[overlaps]["mAP"] = {m: {"R40": [-99.0, -99.0, -99.0]} for m in ("bbox", "3d")}
    bbox = next(t for t in accuracy_tables(plan, scores) if t.key == "bbox")
    row = dict(zip(bbox.columns, bbox.rows[0]))  # projection, noise-free: Car 65 at moderate
    assert row["Cyc. E"] == "n/a" and row["Cyc. M"] == "n/a" and row["Cyc. H"] == "40.0"
    assert row["mAP M"] == fmt_mean(65.0, 20.0)
    assert row["mAP H"] == "-99.0"  # every class has ground truth at hard: cod-eval's own mAP
    assert "no ground-truth objects at Cyclist easy, Cyclist moderate" in bbox.caption
    noise = noise_table(plan, scores)
    assert noise.rows[0][noise.columns.index("Cyc.")] == "n/a"
    assert "Cyclist moderate" in noise.caption and "Cyclist easy" not in noise.caption
    # without the counts (scores of an older run) the cells stay cod-eval's numbers
    old = {name: _with_gt(s) for name, s in _realistic().items()}
    for s in old.values():
        for overlaps in ("kitti_strict", "kitti_loose"):
            s[overlaps]["mAP"] = {m: {"R40": [1.0, 2.0, 3.0]} for m in ("bbox", "3d")}
    old_bbox = next(t for t in accuracy_tables(plan, old) if t.key == "bbox")
    assert "n/a" not in str(old_bbox.rows) and "n/a" not in old_bbox.caption


def test_a_car_rule_without_moderate_ground_truth_says_so():
    scores = {
        name: _with_difficulty_counts(_with_gt(s), Car=[0, 0, 3]) for name, s in _run().items()
    }
    verdicts = _verdicts(scores)
    assert verdicts["clean_bbox_gap"].label == "UNTESTED"
    assert "no ground-truth Car objects at moderate" in verdicts["clean_bbox_gap"].untested
