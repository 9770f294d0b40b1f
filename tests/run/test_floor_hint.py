"""The line a run prints and writes when a floor failed: the budget the floors were read after
and the options that train longer or show how much one seed decides."""

from __future__ import annotations

from hand_scores import prediction as _scores
from hand_scores import printed
from hand_scores import run_scores as _run
from rich.console import Console

from cod_core.benchmark.claims import kitti_verdicts
from cod_core.benchmark.plan import RunSettings, make_plan
from cod_core.benchmark.report import floor_hint, print_results, report_markdown


def _verdicts(cod_clean_bbox: float, cod_3d: float):
    return kitti_verdicts(_run(**{"cod-none": _scores(cod_clean_bbox, cod_3d, 0.0)}))


def test_a_failed_floor_names_the_budget_and_the_options():
    plan = make_plan(RunSettings(detector="pointpillars"))
    hint = floor_hint(plan, _verdicts(59.4, 65.5))
    assert hint is not None
    assert hint.startswith("2 of 2 floors failed after 640 steps of COD (8 epochs of 160 frames)")
    assert "--epochs N" in hint and "--seeds N" in hint

    longer = make_plan(RunSettings(detector="pointpillars", epochs=12))
    one = floor_hint(longer, _verdicts(59.4, 75.0))
    assert one is not None and one.startswith(
        "1 of 2 floors failed after 960 steps of COD (12 epochs"
    )
    # PillarNet's default run trains 12 epochs (plan.TINY_EPOCHS), and its hint says so
    pillarnet = floor_hint(make_plan(RunSettings(detector="pillarnet")), _verdicts(59.4, 65.5))
    assert pillarnet is not None and pillarnet.startswith(
        "2 of 2 floors failed after 960 steps of COD (12 epochs of 160 frames)"
    )


def test_no_hint_when_the_floors_hold_or_in_a_quick_run():
    plan = make_plan(RunSettings(detector="pointpillars"))
    assert floor_hint(plan, _verdicts(60.0, 70.0)) is None
    quick = make_plan(RunSettings(detector="pointpillars", quick=True))
    assert floor_hint(quick, _verdicts(10.0, 10.0)) is None


def test_the_mean_of_several_seeds_does_not_suggest_more_seeds():
    plan = make_plan(RunSettings(detector="pointpillars"))
    hint = floor_hint(plan, _verdicts(59.4, 65.5), seeds=3)
    assert hint is not None and "--epochs N" in hint and "--seeds" not in hint


def test_the_terminal_shows_the_hint_under_the_verdicts():
    plan = make_plan(RunSettings(detector="pointpillars"))
    text = printed(plan, _verdicts(59.4, 75.0))
    assert text.index("[FAIL] floor") < text.index("1 of 2 floors failed after 640 steps")
    assert "floors failed" not in printed(plan, _verdicts(61.0, 75.0))


def test_with_a_data_root_only_the_steps_are_named(tmp_path):
    plan = make_plan(RunSettings(detector="pointpillars", data_root=tmp_path))
    hint = floor_hint(plan, _verdicts(59.4, 65.5))
    assert hint is not None and hint.startswith("2 of 2 floors failed after 640 steps of COD:")
    assert "epochs of" not in hint


def test_report_md_carries_the_hint_under_the_verdicts():
    plan = make_plan(RunSettings(detector="pointpillars"))
    common = dict(
        plan=plan, tables=[], timings={}, training_timings={}, data={}, versions={}, artefacts={}
    )
    failed = report_markdown(verdicts=_verdicts(59.4, 75.0), **common)
    claims = failed.split("## Tables")[0]
    assert "1 of 2 floors failed after 640 steps of COD" in claims
    assert "floors failed" not in report_markdown(verdicts=_verdicts(61.0, 75.0), **common)


def test_one_seed_of_several_prints_no_hint():
    plan = make_plan(RunSettings(detector="pointpillars"))
    console = Console(record=True, width=400)
    print_results(console, plan, [], _verdicts(59.4, 65.5), hint=False)
    text = console.export_text()
    assert "[FAIL] floor" in text and "floors failed" not in text
