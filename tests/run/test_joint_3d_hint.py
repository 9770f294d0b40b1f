"""The line a run prints and writes when the 3D claim failed: what the claim compares under the
default crop (two trainings that differ in the noisy crop) and under ``--train-crop given``."""

from __future__ import annotations

from hand_scores import prediction as _scores
from hand_scores import printed
from hand_scores import run_scores as _run

from cod_core.benchmark.claims import kitti_verdicts
from cod_core.benchmark.plan import RunSettings, make_plan
from cod_core.benchmark.report import claims_markdown, joint_3d_hint


def _verdicts(cod_3d: float, alone_3d: float):
    # the floors hold (80 each), so only the 3D claim decides
    return kitti_verdicts(
        _run(
            **{
                "cod-none": _scores(80.0, cod_3d, 0.0),
                "projection-none": _scores(80.0, alone_3d, 0.0),
            }
        )
    )


def test_a_failed_3d_claim_says_what_it_compares():
    verdicts = _verdicts(71.1, 76.5)
    assert [v.passed for v in verdicts if v.key == "joint_3d_gap"] == [False]
    plan = make_plan(RunSettings(detector="pillarnet"))
    hint = joint_3d_hint(plan, verdicts)
    assert hint is not None and "differs from that detector only in the crop" in hint
    assert "--seeds N judges it" in hint and "--train-crop given" in hint
    assert "--seeds" not in joint_3d_hint(plan, verdicts, seeds=3)
    given = make_plan(RunSettings(detector="pillarnet", train_crop="given"))
    told = joint_3d_hint(given, verdicts)
    assert told is not None and "fused scores' own" in told and "only in the crop" not in told
    untrained = make_plan(RunSettings(detector="pillarnet"), detector_trainable=False)
    own = joint_3d_hint(untrained, verdicts)
    assert own is not None and "COD's own 3D branch" in own
    # nothing to say when the claim held (within 3 points), or in a --quick run
    assert joint_3d_hint(plan, _verdicts(75.0, 76.5)) is None
    assert joint_3d_hint(make_plan(RunSettings(detector="pillarnet", quick=True)), verdicts) is None


def test_the_report_and_the_terminal_show_it_under_the_verdicts():
    plan = make_plan(RunSettings(detector="pillarnet"))
    lines = claims_markdown(plan, _verdicts(71.1, 76.5))
    assert lines[-1].startswith("The 3D claim reads COD's fused 3D scores")
    assert lines.index(lines[-1]) > max(i for i, x in enumerate(lines) if x.startswith("- **"))
    text = printed(plan, _verdicts(71.1, 76.5))
    assert text.index("[FAIL] claim") < text.index("The 3D claim reads COD's fused 3D scores")
    assert "The 3D claim" not in printed(plan, _verdicts(75.0, 76.5))
