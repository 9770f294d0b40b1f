"""The devkit's numbers where inputs are unusual: scores far below zero (the devkit starts its
search at NO_DETECTION = -10000000), and the per-class, per-difficulty ground-truth counts
cod-eval reports beside the AP (``settings.ground_truth``)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from cod_eval import evaluate_kitti

DEVKIT_KEYS = {"bbox": "detection", "3d": "detection_3d"}


@pytest.mark.parametrize("shift", [-20000.0, -5e6])
def test_scores_far_below_zero_give_the_devkit_numbers(shared_dir: Path, tmp_path, shift) -> None:
    """The devkit only compares scores, from NO_DETECTION = -10000000 up: log-probabilities or
    logits far below 0 score as the same ranking does (cod-eval once stopped at -10000 and
    scored every AP 0 without a word)."""
    fixture = shared_dir / "fixtures" / "kitti_eval"
    expected = json.loads((fixture / "expected_official_devkit.json").read_text())
    shifted = tmp_path / "results" / "data"
    shifted.mkdir(parents=True)
    for path in sorted((fixture / "results" / "data").glob("*.txt")):
        lines = [line.split() for line in path.read_text().splitlines() if line.strip()]
        text = "".join(" ".join([*f[:15], f"{float(f[15]) + shift:.4f}"]) + "\n" for f in lines)
        (shifted / path.name).write_text(text)
    result = evaluate_kitti(fixture / "label_2", shifted.parent, metrics=("bbox", "3d"))
    for cls in ("Car", "Pedestrian", "Cyclist"):
        for metric in ("bbox", "3d"):
            ref = expected[f"{cls.lower()}_{DEVKIT_KEYS[metric]}"]["R40"]
            assert result.ap[cls][metric].r40 == pytest.approx(ref, abs=0.01), (cls, metric)


def test_ground_truth_counts_per_difficulty_follow_the_devkit_rules(shared_dir: Path) -> None:
    """``settings.ground_truth``: per class and difficulty, the objects that count for recall,
    counted here from the label text with the devkit's limits (evaluate_object.cpp: height
    above MIN_HEIGHT 40/25/25 px, MAX_OCCLUSION 0/1/2, MAX_TRUNCATION 0.15/0.3/0.5; only the
    class itself)."""
    fixture = shared_dir / "fixtures" / "kitti_eval"
    result = evaluate_kitti(fixture / "label_2", fixture / "results")
    limits = [(40.0, 0, 0.15), (25.0, 1, 0.3), (25.0, 2, 0.5)]
    expected = {c: [0, 0, 0] for c in ("Car", "Pedestrian", "Cyclist")}
    for path in sorted((fixture / "label_2").glob("*.txt")):
        for line in path.read_text().splitlines():
            f = line.split()
            if not f or f[0] not in expected:
                continue
            height, occlusion, truncation = float(f[7]) - float(f[5]), int(f[2]), float(f[1])
            for d, (min_h, max_occ, max_trunc) in enumerate(limits):
                if height > min_h and occlusion <= max_occ and truncation <= max_trunc:
                    expected[f[0]][d] += 1
    assert result.ground_truth == expected
    assert result.to_dict()["settings"]["ground_truth"] == expected
    assert all(sum(counts) > 0 for counts in expected.values())  # the fixture has every class
    counted = {c: result.ap[c]["bbox"].curves[1].n_gt for c in expected}  # the curves agree
    assert counted == {c: expected[c][1] for c in expected}
