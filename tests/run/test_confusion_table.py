"""The report's class-confusion table (cod-eval's class_confusion of the detector alone and COD)."""

from __future__ import annotations

from hand_scores import run_scores

from cod_core.benchmark.plan import RunPlan, RunSettings, make_plan
from cod_core.benchmark.tables import confusion_table


def _plan(**settings) -> RunPlan:
    return make_plan(RunSettings(detector="pillarnet", **settings))


def test_the_report_table_and_older_scores_without_it():
    row = {"Car": 0, "Pedestrian": 15, "Cyclist": 3, "other": 0, "missed": 1, "objects": 19}
    confusion = {"iou_3d": 0.25, "counts": {c: dict(row) for c in ("Car", "Pedestrian",
                                                                    "Cyclist")}}  # fmt: skip
    scores = run_scores()
    for name in scores:
        scores[name]["class_confusion"] = confusion
    plan = _plan()
    table = confusion_table(plan, scores)
    assert [r[:2] for r in table.rows][:3] == [("pillarnet alone", c) for c in
                                              ("Car", "Ped.", "Cyc.")]  # fmt: skip
    assert table.rows[2][2:] == ("0", "15", "3", "0", "1", "19")
    assert [r[0] for r in table.rows][3:] == ["COD"] * 3
    # a mean over seeds keeps one decimal
    scores["cod-none"]["class_confusion"] = {
        "iou_3d": 0.25, "counts": {c: dict(row, Pedestrian=14.5) for c in confusion["counts"]}
    }  # fmt: skip
    assert confusion_table(plan, scores).rows[4][3] == "14.5"
    # scores evaluated before the confusion existed: no table (run_tables leaves it out; the
    # micro run's test checks the table in a report)
    assert confusion_table(plan, run_scores()) is None
    with_ablation = {**scores, "cod_clean-none": scores["cod-none"]}
    ablation = confusion_table(_plan(ablation=True), with_ablation)
    assert [r[0] for r in ablation.rows][3:6] == ["COD, trained without noise"] * 3
