"""Bad input to cod-eval, case by case (issue 12): one line naming the file, exit 1 on the
CLI, never a traceback, a hang or a silently wrong number."""

from __future__ import annotations

import os
import re
import signal
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from cod_eval import (
    KittiFormatError,
    KittiObjects,
    evaluate_cp_frames,
    evaluate_kitti,
    evaluate_kitti_frames,
    read_kitti_file,
    read_split,
)
from cod_eval.cli import main
from cod_eval.kitti_dirs import NoResultsWarning, load_kitti_dirs

LABEL = "Car 0.00 0 -1.57 100.00 150.00 200.00 250.00 1.50 1.60 3.90 1.00 1.70 20.00 -1.60"
RESULT = LABEL + " 0.9000"
SHORT = " ".join(RESULT.split()[:-1])  # 15 columns: a result line without its score


def _folders(tmp_path: Path, label: str, result: str | None, fid: str = "000000"):
    gt, res = tmp_path / "label_2", tmp_path / "out" / "data"
    gt.mkdir(parents=True, exist_ok=True)
    res.mkdir(parents=True, exist_ok=True)
    (gt / f"{fid}.txt").write_text(label)
    if result is not None:
        (res / f"{fid}.txt").write_text(result)
    return gt, res


def _one_line_error(res, *needles: str) -> str:
    assert res.exit_code == 1, res.output
    lines = res.stderr.strip().splitlines()
    assert lines and lines[-1].startswith("Error: "), res.output
    assert "Traceback" not in res.output
    for needle in needles:
        assert needle in lines[-1], lines[-1]
    return lines[-1]


# 1. every line has exactly its column count -------------------------------------------

SHIFTED = {
    # a line without its score, the next with an extra leading number: same token count
    "short then long": (f"{SHORT}\n0.5 {RESULT}\n", 1),
    # two records merged on one line plus a blank line: same line count
    "merged plus blank line": (f"{RESULT} {RESULT}\n\n", 1),
    "merged after a good line": (f"{RESULT}\n{RESULT} {RESULT}\n \n", 2),
}


@pytest.mark.parametrize("case", sorted(SHIFTED))
def test_folder_loader_rejects_lines_of_the_wrong_length(tmp_path: Path, case: str) -> None:
    text, bad_line = SHIFTED[case]
    gt, res = _folders(tmp_path, LABEL + "\n", text)
    for load in (
        lambda: load_kitti_dirs(gt, res),
        lambda: read_kitti_file(res / "000000.txt", kind="result"),
    ):
        with pytest.raises(KittiFormatError, match=rf"000000\.txt:{bad_line}: expected 16 columns"):
            load()


def test_merged_label_lines_are_rejected(tmp_path: Path) -> None:
    gt, res = _folders(tmp_path, f"{LABEL} {LABEL}\n\n", RESULT + "\n")
    with pytest.raises(KittiFormatError, match=r"label_2/000000\.txt:1: expected 15 columns"):
        load_kitti_dirs(gt, res)


ACCEPTED_FORMS = {
    "tabs and double spaces": RESULT.replace(" ", "\t", 3).replace(" ", "  ", 2),
    "CRLF line ends": RESULT + "\r\n" + RESULT + "\r\n",
    "no final newline": RESULT + "\n" + RESULT,
    "blank and trailing-space lines": "\n" + RESULT + "   \n \t\n" + RESULT + "\n\n",
}


@pytest.mark.parametrize("form", sorted(ACCEPTED_FORMS))
def test_accepted_forms_stay_valid(tmp_path: Path, form: str) -> None:
    gt, res = _folders(tmp_path, LABEL + "\n", ACCEPTED_FORMS[form])
    loaded = load_kitti_dirs(gt, res)
    want = read_kitti_file(
        _folders(tmp_path / "ref", LABEL, RESULT)[1] / "000000.txt", kind="result"
    )
    for got in loaded.dt[0], read_kitti_file(res / "000000.txt", kind="result"):
        assert list(got.names) == ["Car"] * len(got)
        np.testing.assert_array_equal(got.bbox[0], want.bbox[0])
        np.testing.assert_array_equal(got.score[:1], want.score)


# 2. no result file names a ground-truth frame -----------------------------------------


def test_stray_log_beside_data_folder_uses_data(tmp_path: Path) -> None:
    gt, res = _folders(tmp_path, LABEL + "\n", RESULT + "\n")
    (res.parent / "log.txt").write_text("training finished\n")
    loaded = load_kitti_dirs(gt, res.parent)
    assert loaded.missing_results == [] and len(loaded.dt[0]) == 1


def test_result_files_naming_no_frame_are_loud(tmp_path: Path) -> None:
    gt, res = _folders(tmp_path, LABEL + "\n", None)
    (res / "000123.txt").write_text(RESULT + "\n")
    (res / "log.txt").write_text("hello\n")
    with pytest.warns(NoResultsWarning, match="none of the 1 frames has a result file"):
        result = evaluate_kitti(gt, res)
    assert result.frames_without_results == 1
    assert any("'000123.txt'" in m and "name no ground-truth frame" in m for m in result.messages)
    cli = CliRunner().invoke(main, ["kitti", str(gt), str(res), "--json", str(tmp_path / "j")])
    _one_line_error(cli, str(res), "none of the 1 frames has a result file")
    assert not (tmp_path / "j").exists()
    cp = CliRunner().invoke(main, ["cp", str(gt), str(res)])
    _one_line_error(cp, "none of the 1 frames")


def test_partly_missing_results_still_reported_and_exit_0(tmp_path: Path) -> None:
    gt, res = _folders(tmp_path, LABEL + "\n", RESULT + "\n")
    (gt / "000001.txt").write_text(LABEL + "\n")
    cli = CliRunner().invoke(main, ["kitti", str(gt), str(res), "--metrics", "bbox"])
    assert cli.exit_code == 0
    assert "1 of 2 frames have no result file" in cli.stderr


# 3. a frame or a class given twice, a NaN threshold ----------------------------------


def test_split_listing_a_frame_twice(tmp_path: Path) -> None:
    gt, res = _folders(tmp_path, LABEL + "\n", RESULT + "\n")
    twice = tmp_path / "twice.txt"
    twice.write_text("000000\n# c\n000000\n")
    with pytest.raises(KittiFormatError, match=r"twice\.txt:3: frame '000000' is listed twice"):
        read_split(twice)
    padded = tmp_path / "padded.txt"
    padded.write_text("0\n000000\n")
    with pytest.raises(KittiFormatError, match="are the same label file"):
        load_kitti_dirs(gt, res, split=padded)
    cli = CliRunner().invoke(main, ["kitti", str(gt), str(res), "--split", str(twice)])
    _one_line_error(cli, str(twice), "listed twice")


@pytest.mark.parametrize("command", ["kitti", "cp"])
def test_class_given_twice(tmp_path: Path, command: str) -> None:
    gt, res = _folders(tmp_path, LABEL + "\n", RESULT + "\n")
    cli = CliRunner().invoke(main, [command, str(gt), str(res), "--classes", "Car,car"])
    assert cli.exit_code == 2 and "class Car is given twice" in cli.output


def test_frame_api_rejects_a_class_twice_and_a_nan_threshold(tmp_path: Path) -> None:
    gt, res = _folders(tmp_path, LABEL + "\n", RESULT + "\n")
    loaded = load_kitti_dirs(gt, res)
    with pytest.raises(ValueError, match="given twice"):
        evaluate_kitti_frames(loaded.gt, loaded.dt, classes=["Car", "Car"])
    with pytest.raises(ValueError, match="given twice"):
        evaluate_cp_frames(loaded.gt, loaded.dt, classes=["Car", "CAR"])
    with pytest.raises(ValueError, match="score_threshold must be a finite number, got nan"):
        evaluate_cp_frames(loaded.gt, loaded.dt, score_threshold=float("nan"))


@pytest.mark.parametrize("value", ["nan", "inf", "-inf"])
def test_cli_rejects_a_non_finite_score_threshold(tmp_path: Path, value: str) -> None:
    gt, res = _folders(tmp_path, LABEL + "\n", RESULT + "\n")
    cli = CliRunner().invoke(main, ["cp", str(gt), str(res), "--score-threshold", value])
    assert cli.exit_code == 2 and "must be a finite number" in cli.output


# 4. a UTF-8 byte-order mark -------------------------------------------------------------


def test_byte_order_mark_is_dropped(tmp_path: Path) -> None:
    bom = "\ufeff"
    gt, res = _folders(tmp_path, bom + LABEL + "\n", bom + RESULT + "\n")
    split = tmp_path / "val.txt"
    split.write_text(bom + "000000\n", encoding="utf-8")
    loaded = load_kitti_dirs(gt, res, split=split)
    assert list(loaded.gt[0].names) == ["Car"] and list(loaded.dt[0].names) == ["Car"]
    assert list(read_kitti_file(gt / "000000.txt", kind="label").names) == ["Car"]
    assert evaluate_kitti(gt, res, metrics=["bbox"]).ap["Car"]["bbox"].r11[0] > 0


# 5. finite as float32 ------------------------------------------------------------------


@pytest.mark.parametrize(
    ("old", "new", "column"),
    [("1.00 1.70", "1e300 1.70", "column 12 (location x)"), ("0.9000", "-4e38", "column 16")],
)
def test_values_beyond_float32_are_rejected(
    tmp_path: Path, old: str, new: str, column: str
) -> None:
    gt, res = _folders(tmp_path, LABEL + "\n", RESULT.replace(old, new) + "\n")
    for load in (
        lambda: load_kitti_dirs(gt, res),
        lambda: read_kitti_file(res / "000000.txt", kind="result"),
    ):
        with pytest.raises(
            KittiFormatError,
            match=rf"000000\.txt:1: {re.escape(column)}.*not a finite number as float32",
        ):
            load()
    with pytest.raises(ValueError, match="location contains NaN or infinity"):
        KittiObjects(
            frame_id="f", names=["Car"], truncation=[0], occlusion=[0], alpha=[0],
            bbox=[[0, 0, 1, 1]], dimensions=[[1, 1, 1]], location=[[1e300, 0, 0]], rotation_y=[0],
        )  # fmt: skip


def test_messages_print_nan_not_numpy_repr(tmp_path: Path) -> None:
    gt, res = _folders(tmp_path, LABEL + "\n", RESULT.replace("0.9000", "nan") + "\n")
    cli = CliRunner().invoke(main, ["kitti", str(gt), str(res)])
    line = _one_line_error(cli, "column 16 (score) is nan, not a finite number")
    assert "np.float64" not in line


# 7. not a regular file -----------------------------------------------------------------


def _directory(path: Path) -> None:
    path.unlink()
    path.mkdir()


def _loop(path: Path) -> None:
    path.unlink()
    path.symlink_to(path)


def _dangling(path: Path) -> None:
    path.unlink()
    path.symlink_to(path.with_name("gone.txt"))


def _fifo(path: Path) -> None:
    path.unlink()
    os.mkfifo(path)


NOT_A_FILE: dict[str, tuple[Callable[[Path], None], str]] = {
    "directory": (_directory, "is a folder, not a file"),
    "symlink loop": (_loop, "symbolic link loop"),
    "dangling link": (_dangling, "dangling symbolic link"),
    "fifo": (_fifo, "is a FIFO (named pipe), not a regular file"),
}


@pytest.fixture
def no_hang() -> Iterator[None]:
    """Fail (instead of hanging the suite) if the test blocks for 30 s, e.g. on a FIFO."""

    def alarm(signum, frame):
        raise TimeoutError("blocked for 30 s (reading a FIFO?)")

    previous = signal.signal(signal.SIGALRM, alarm)
    signal.alarm(30)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, previous)


@pytest.mark.parametrize("which", ["label", "result"])
@pytest.mark.parametrize("case", sorted(NOT_A_FILE))
def test_path_that_is_not_a_regular_file(tmp_path: Path, no_hang, case: str, which: str) -> None:
    gt, res = _folders(tmp_path, LABEL + "\n", RESULT + "\n")
    path = (gt if which == "label" else res) / "000000.txt"
    make, message = NOT_A_FILE[case]
    make(path)
    cli = CliRunner().invoke(main, ["kitti", str(gt), str(res)])
    _one_line_error(cli, f"Error: {path}: {message}")


def _under_a_file(tmp_path: Path) -> Path:
    (tmp_path / "plain").write_text("x")
    return tmp_path / "plain" / "report"


@pytest.mark.parametrize("option", ["--json", "--markdown", "--plot-dir"])
def test_report_target_under_a_regular_file(tmp_path: Path, option: str) -> None:
    gt, res = _folders(tmp_path, LABEL + "\n", RESULT + "\n")
    target = _under_a_file(tmp_path)
    cli = CliRunner().invoke(main, ["kitti", str(gt), str(res), option, str(target)])
    _one_line_error(cli, str(target), "is a file, not a folder")
    assert "AP" not in cli.stdout  # checked before any work: no table printed


def test_report_target_that_is_a_folder(tmp_path: Path) -> None:
    gt, res = _folders(tmp_path, LABEL + "\n", RESULT + "\n")
    cli = CliRunner().invoke(main, ["cp", str(gt), str(res), "--json", str(tmp_path)])
    _one_line_error(cli, str(tmp_path), "is a folder, not a file")


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write into a read-only folder")
def test_report_target_in_an_unwritable_folder(tmp_path: Path) -> None:
    gt, res = _folders(tmp_path, LABEL + "\n", RESULT + "\n")
    locked = tmp_path / "locked"
    locked.mkdir(mode=0o500)
    cli = CliRunner().invoke(main, ["kitti", str(gt), str(res), "--json", str(locked / "r.json")])
    _one_line_error(cli, str(locked), "permission denied")


def test_write_error_after_the_check_is_one_line_and_comes_before_tables(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import cod_eval.report

    def fail(path, result):
        raise PermissionError(13, "Permission denied", str(path))

    monkeypatch.setattr(cod_eval.report, "write_json", fail)
    gt, res = _folders(tmp_path, LABEL + "\n", RESULT + "\n")
    out = tmp_path / "r.json"
    cli = CliRunner().invoke(main, ["kitti", str(gt), str(res), "--json", str(out)])
    assert _one_line_error(cli) == f"Error: {out}: Permission denied"
    assert "AP" not in cli.stdout


FOLDER_PROBLEMS: dict[str, tuple[Callable[[Path], None], str]] = {
    "a file": (lambda p: p.write_text("x"), "is not a folder"),
    "a symlink loop": (lambda p: p.symlink_to(p), "is a symbolic link loop"),
    "a dangling link": (lambda p: p.symlink_to(p.with_name("gone")), "is a dangling symbolic link"),
}


@pytest.mark.parametrize("which", ["gt", "result"])
@pytest.mark.parametrize("case", sorted(FOLDER_PROBLEMS))
def test_folder_argument_that_is_not_a_folder(tmp_path: Path, case: str, which: str) -> None:
    gt, res = _folders(tmp_path, LABEL + "\n", RESULT + "\n")
    bad = tmp_path / "bad"
    make, message = FOLDER_PROBLEMS[case]
    make(bad)
    args = [str(bad), str(res)] if which == "gt" else [str(gt), str(bad)]
    cli = CliRunner().invoke(main, ["kitti", *args])
    _one_line_error(cli, f"Error: {bad}: ", message)
