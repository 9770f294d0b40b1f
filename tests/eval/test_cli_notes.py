"""The cod-eval command's help, notes and report files (issue 12): ``-h``, CP described
inline, the R40 ground-truth note, numpy warnings as one line, plots checked first, 0644."""

from __future__ import annotations

import os
import stat
import warnings
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

import cod_eval.evaluate
import cod_eval.plots
from cod_eval import KittiObjects, evaluate_kitti_frames
from cod_eval.cli import main
from cod_eval.results import N_SAMPLE_PTS

LABEL = "Car 0.00 0 -1.57 100.00 150.00 200.00 250.00 1.50 1.60 3.90 1.00 1.70 20.00 -1.60"
RESULT = LABEL + " 0.9000"


def _folders(tmp_path: Path) -> tuple[Path, Path]:
    gt, res = tmp_path / "label_2", tmp_path / "out" / "data"
    gt.mkdir(parents=True)
    res.mkdir(parents=True)
    (gt / "000000.txt").write_text(LABEL + "\n")
    (res / "000000.txt").write_text(RESULT + "\n")
    return gt, res


@pytest.mark.parametrize("args", [[], ["kitti"], ["cp"], ["bench"]])
def test_short_help_option_works_like_long(args: list[str]) -> None:
    short = CliRunner().invoke(main, [*args, "-h"])
    long = CliRunner().invoke(main, [*args, "--help"])
    assert short.exit_code == 0 and short.output == long.output and "Usage:" in short.output


def test_cp_help_describes_cp_without_a_design_document() -> None:
    res = CliRunner().invoke(main, ["cp", "--help"])
    assert res.exit_code == 0
    assert "DESIGN" not in res.output
    assert "TCD" in res.output and "Hungarian" in res.output and "--iou-2d" in res.output


def _frame(i: int, *, score: float | None) -> KittiObjects:
    x = float(i % 7) * 4.0 - 12.0
    z = 10.0 + 3.0 * (i // 7)
    return KittiObjects(
        frame_id=f"{i:06d}",
        names=["Car"],
        truncation=None if score is not None else [0.0],
        occlusion=None if score is not None else [0],
        alpha=[0.0],
        bbox=[[100.0, 100.0, 200.0, 180.0]],
        dimensions=[[1.5, 1.6, 3.9]],
        location=[[x, 1.7, z]],
        rotation_y=[0.0],
        score=None if score is None else [score],
    )


@pytest.mark.parametrize("n_gt", [12, N_SAMPLE_PTS - 1, N_SAMPLE_PTS])
def test_few_ground_truth_objects_get_a_note_with_the_number(n_gt: int) -> None:
    gt = [_frame(i, score=None) for i in range(n_gt)]
    dt = [_frame(i, score=1.0 - i / 100) for i in range(n_gt)]  # perfect detections
    result = evaluate_kitti_frames(gt, dt, classes=["Car"], metrics=["bbox"])
    r40 = result.ap["Car"]["bbox"].r40
    notes = [m for m in result.messages if m.startswith("Car: few ground-truth objects")]
    if n_gt < N_SAMPLE_PTS:
        assert all(v < 100.0 for v in r40)  # what the note warns about
        assert len(notes) == 1 and f"easy {n_gt}, moderate {n_gt}, hard {n_gt}" in notes[0]
    else:
        assert r40 == pytest.approx([100.0] * 3) and notes == []


def test_cli_prints_the_few_objects_note(tmp_path: Path) -> None:
    gt, res = _folders(tmp_path)
    cli = CliRunner().invoke(main, ["kitti", str(gt), str(res), "--classes", "Car,Cyclist"])
    assert cli.exit_code == 0
    assert "Warning: Car: few ground-truth objects (easy 1, moderate 1, hard 1)" in cli.stderr
    assert "Warning: Cyclist: no ground-truth objects, so its AP is 0" in cli.stderr


def test_numpy_runtime_warnings_become_one_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    real = cod_eval.evaluate.evaluate_kitti

    def noisy(*args, **kwargs):
        with np.errstate(over="warn"):
            np.float64(1e300) * np.float64(1e300)
            np.float64(1e300) * np.float64(1e300)
        return real(*args, **kwargs)

    monkeypatch.setattr(cod_eval.evaluate, "evaluate_kitti", noisy)
    gt, res = _folders(tmp_path)
    with warnings.catch_warnings():
        warnings.simplefilter("always")
        cli = CliRunner().invoke(main, ["kitti", str(gt), str(res), "--metrics", "bbox"])
    assert cli.exit_code == 0
    assert "RuntimeWarning" not in cli.stderr
    numeric = [line for line in cli.stderr.splitlines() if "numpy reported" in line]
    assert numeric == [
        "Warning: numpy reported 'overflow encountered in scalar multiply' during evaluation "
        "(extreme input values?)"
    ]


def test_plot_dir_without_matplotlib_fails_before_any_work(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def missing():
        raise cod_eval.plots.PlotUnavailableError("precision-recall plots need matplotlib")

    def never(*args, **kwargs):
        raise AssertionError("evaluation ran although the plots cannot be drawn")

    monkeypatch.setattr(cod_eval.plots, "_pyplot", missing)
    monkeypatch.setattr(cod_eval.evaluate, "evaluate_kitti", never)
    gt, res = _folders(tmp_path)
    cli = CliRunner().invoke(main, ["kitti", str(gt), str(res), "--plot-dir", str(tmp_path / "p")])
    assert cli.exit_code == 1
    assert cli.stderr.strip() == "Error: precision-recall plots need matplotlib"


def test_reports_are_written_with_open_permissions(tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    gt, res = _folders(tmp_path)
    out = tmp_path / "reports"
    args = ["kitti", str(gt), str(res), "--metrics", "bbox", "--classes", "Car"]
    args += ["--json", str(out / "k.json"), "--markdown", str(out / "k.md")]
    cli = CliRunner().invoke(main, [*args, "--plot-dir", str(out / "plots")])
    assert cli.exit_code == 0, cli.output
    umask = os.umask(0o022)
    os.umask(umask)
    written = [out / "k.json", out / "k.md", out / "plots" / "car_bbox.png"]
    for path in written:
        assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~umask, path
    assert not list(out.rglob(".*.tmp"))


@pytest.mark.parametrize(
    ("args", "says"),
    [(["kitti", "--classes", ","], "--classes: ',' names nothing"),
     (["kitti", "--metrics", " ,"], "--metrics: ' ,' names nothing"),
     (["cp", "--iou-3d", "0"], "0.0 is not in the range 0<x<=1"),
     (["cp", "--iou-2d", "0"], "0.0 is not in the range 0<x<=1")],
)  # fmt: skip
def test_options_that_name_nothing_or_pair_everything_are_refused(tmp_path, args, says) -> None:
    """Before, ``--classes ,`` evaluated the default classes and an overlap of 0 paired boxes
    that do not overlap at all."""
    gt, res = _folders(tmp_path)
    command, *options = args
    result = CliRunner().invoke(main, [command, str(gt), str(res.parent), *options])
    assert result.exit_code == 2 and says in result.output, result.output
