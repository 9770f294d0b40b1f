"""The PASS / FAIL rules of the benchmark's claims and floors, on hand-made score dicts."""

from __future__ import annotations

from hand_scores import prediction as _scores
from hand_scores import run_scores as _run

from cod_core.benchmark.claims import dair_verdicts, kitti_verdicts
from cod_core.benchmark.plan import CLASS_NAMES


def _verdicts(scores) -> dict:
    return {v.key: v for v in kitti_verdicts(scores)}


def test_every_claim_passes_and_fails_on_its_own_numbers():
    good = _run(
        **{
            "cod-paper": _scores(60.0, 75.0, 50.0),
            "projection-paper": _scores(40.0, 76.0, 10.0),
            "matching-paper": _scores(40.0, 76.0, 49.9),
            "cod-none": _scores(62.0, 74.0, 60.0),
            "projection-none": _scores(71.9, 76.9, 60.0),
        }
    )
    verdicts = _verdicts(good)
    assert all(v.passed for v in verdicts.values()), [v for v in verdicts.values() if not v.passed]
    assert "x1.50" in verdicts["noisy_bbox_ratio"].numbers

    bad = dict(good)
    bad["projection-paper"] = _scores(40.1, 76.0, 10.0)  # ratio just under 1.5
    bad["matching-paper"] = _scores(40.0, 76.0, 50.1)  # matching's CP above COD's
    bad["projection-none"] = _scores(72.1, 77.1, 60.0)  # bbox gap 10.1, 3D gap 3.1
    verdicts = _verdicts(bad)
    assert [k for k, v in verdicts.items() if not v.passed] == [
        "noisy_bbox_ratio",
        "noisy_cp",
        "clean_bbox_gap",
        "joint_3d_gap",
    ]


def test_floors_are_the_issue_numbers():
    at_floor = _verdicts(_run(**{"cod-none": _scores(60.0, 70.0, 0.0)}))
    below = _verdicts(_run(**{"cod-none": _scores(59.9, 69.9, 0.0)}))
    assert at_floor["floor_bbox"].passed and at_floor["floor_3d"].passed
    assert not below["floor_bbox"].passed and not below["floor_3d"].passed


def test_zero_everywhere_does_not_pass_the_ratio_claim():
    assert not _verdicts(_run())["noisy_bbox_ratio"].passed


def test_dair_collapse_needs_twice_the_projection():
    scores = _run(
        **{"cod-none": _scores(30.0, 0.0, 5.0), "projection-none": _scores(15.0, 0.0, 1.0)}
    )
    assert {v.key: v.passed for v in dair_verdicts(scores)} == {
        "dair_projection_collapse": True,
        "dair_cp": True,
    }
    scores["projection-none"] = _scores(15.1, 0.0, 1.0)
    assert not dair_verdicts(scores)[0].passed


def test_a_class_neither_method_finds_is_marked_untested():
    scores = _run(
        **{"cod-paper": _scores(60.0, 75.0, 0.0), "matching-paper": _scores(40.0, 76.0, 0.0)}
    )
    numbers = _verdicts(scores)["noisy_cp"].numbers
    assert numbers.count("untested: neither method finds one") == len(CLASS_NAMES)
    scores["cod-paper"] = _scores(60.0, 75.0, 5.0)
    assert "untested" not in _verdicts(scores)["noisy_cp"].numbers


def test_an_untested_class_says_where_the_detector_alone_put_its_objects():
    scores = _run(
        **{"cod-paper": _scores(60.0, 75.0, 0.0), "matching-paper": _scores(40.0, 76.0, 0.0)}
    )
    row = {"Car": 0, "Pedestrian": 15, "Cyclist": 0, "other": 0, "missed": 4, "objects": 19}
    nobody = {"Car": 0, "Pedestrian": 0, "Cyclist": 0, "other": 0, "missed": 7, "objects": 7}
    scores["projection-none"]["class_confusion"] = {
        "iou_3d": 0.25,
        "counts": {"Car": dict(nobody), "Pedestrian": dict(nobody), "Cyclist": row},
    }
    numbers = _verdicts(scores)["noisy_cp"].numbers
    assert (
        "Cyclist 0.0 vs 0.0 (untested: neither method finds one; the detector alone finds 15 of "
        "the 19 objects but labels them Pedestrian (class confusion table))" in numbers
    )
    assert numbers.count("untested: neither method finds one)") == 2  # Car, Pedestrian: none
    # a mean over seeds keeps one decimal
    row["Pedestrian"] = 14 + 1 / 3
    assert "finds 14.3 of the 19" in _verdicts(scores)["noisy_cp"].numbers
    row["Pedestrian"] = 0.04  # a mean that rounds to 0: nothing to say
    assert "(untested: neither method finds one)" in _verdicts(scores)["noisy_cp"].numbers
    assert "finds 0 of" not in _verdicts(scores)["noisy_cp"].numbers
    row["Pedestrian"] = 14 + 1 / 3
    assert (
        "finds 14.3 of the 19"
        in dair_verdicts(
            {**scores, "cod-none": scores["cod-paper"], "matching-none": scores["matching-paper"]}
        )[1].numbers
    )
