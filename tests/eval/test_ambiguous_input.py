"""Input that used to give a silently wrong number (tester's report): a result folder with
``.txt`` files beside ``data/``, a class name that is no KITTI type, an inverted 2D box, and
two files naming one frame (``3.txt`` beside ``000003.txt``)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from click.testing import CliRunner

from cod_eval import KittiFormatError, evaluate_cp, evaluate_kitti, read_kitti_file
from cod_eval.cli import main
from cod_eval.kitti_dirs import load_kitti_dirs

LABEL = "Car 0.00 0 -1.57 100.00 150.00 200.00 250.00 1.50 1.60 3.90 1.00 1.70 20.00 -1.60"
RESULT = LABEL + " 0.9000"
BOX = "100.00 150.00 200.00 250.00"
INVERTED = {"x": "200.00 150.00 100.00 250.00", "y": "100.00 250.00 200.00 150.00"}


def _folders(tmp_path: Path, frames: int = 2) -> tuple[Path, Path]:
    gt, res = tmp_path / "label_2", tmp_path / "out" / "data"
    gt.mkdir(parents=True)
    res.mkdir(parents=True)
    for i in range(frames):
        (gt / f"{i:06d}.txt").write_text(LABEL + "\n")
        (res / f"{i:06d}.txt").write_text(RESULT + "\n")
    return gt, res


def _one_line_error(res, *needles: str) -> str:
    assert res.exit_code == 1, res.output
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("Error: "), res.output
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


# 1. result files both in RESULTS/ and in RESULTS/data/ ----------------------------------


def test_result_files_beside_a_data_folder_are_ambiguous(tmp_path: Path) -> None:
    gt, res = _folders(tmp_path)
    shutil.copy(res / "000000.txt", res.parent / "000000.txt")
    for load in (lambda: load_kitti_dirs(gt, res.parent), lambda: evaluate_cp(gt, res.parent)):
        with pytest.raises(KittiFormatError, match=r"out: ambiguous result folder"):
            load()
    cli = CliRunner().invoke(main, ["kitti", str(gt), str(res.parent)])
    _one_line_error(cli, str(res.parent), "'000000.txt'", "data/")
    # either folder alone, or a stray non-frame file beside data/, stays fine
    assert len(load_kitti_dirs(gt, res).dt[1]) == 1
    (res.parent / "000000.txt").rename(res.parent / "log.txt")
    assert load_kitti_dirs(gt, res.parent).missing_results == []


# 2. a class that is no KITTI type ------------------------------------------------------


def test_unknown_result_class_is_reported_with_its_line_count(tmp_path: Path) -> None:
    gt, res = _folders(tmp_path)
    typo = RESULT.replace("Car", "Cars", 1)
    (res / "000000.txt").write_text(f"{typo}\n{typo}\n")
    (res / "000001.txt").write_text(f"{typo}\n{RESULT}\n")
    result = evaluate_kitti(gt, res, metrics=["bbox"])
    notes = [m for m in result.messages if "'Cars'" in m]
    assert len(notes) == 1, result.messages
    assert str(res) in notes[0] and "3 result lines" in notes[0] and "2 files" in notes[0]
    assert "not a KITTI type" in notes[0] and "not evaluated" in notes[0]
    assert any("'Cars'" in m for m in evaluate_cp(gt, res).messages)
    cli = CliRunner().invoke(main, ["kitti", str(gt), str(res), "--metrics", "bbox"])
    assert cli.exit_code == 0, cli.output
    assert any(
        line.startswith("Warning: ") and "'Cars'" in line for line in cli.stderr.splitlines()
    )


def test_unknown_label_class_is_reported_like_a_result_class(tmp_path: Path) -> None:
    gt, res = _folders(tmp_path)
    (gt / "000000.txt").write_text(LABEL.replace("Car", "Cars", 1) + "\n")
    notes = [m for m in evaluate_kitti(gt, res).messages if "'Cars'" in m]
    assert len(notes) == 1 and str(gt) in notes[0] and "1 label line " in notes[0]


def test_known_kitti_types_in_any_case_are_not_reported(tmp_path: Path) -> None:
    gt, res = _folders(tmp_path)
    kinds = [
        "car",
        "CAR",
        "Van",
        "Truck",
        "Tram",
        "Misc",
        "DontCare",
        "Person_sitting",
        "Trafficcone",
        "Barrowlist",
        "Bus",
    ]  # DAIR-V2X-I's own types are expected too
    (res / "000000.txt").write_text("".join(RESULT.replace("Car", k, 1) + "\n" for k in kinds))
    (gt / "000001.txt").write_text("".join(LABEL.replace("Car", k, 1) + "\n" for k in kinds))
    result = evaluate_kitti(gt, res, metrics=["bbox"])
    assert not [m for m in result.messages if "KITTI type" in m], result.messages
    assert result.ap["Car"]["bbox"].r40[0] > 0  # 'car' and 'CAR' count as Car (strcasecmp)


# 3. inverted 2D boxes ------------------------------------------------------------------


@pytest.mark.parametrize("axis", sorted(INVERTED))
def test_inverted_result_box_is_a_malformed_line(tmp_path: Path, axis: str) -> None:
    gt, res = _folders(tmp_path)
    (res / "000001.txt").write_text(f"{RESULT}\n{RESULT.replace(BOX, INVERTED[axis])}\n")
    for load in (
        lambda: load_kitti_dirs(gt, res),
        lambda: read_kitti_file(res / "000001.txt", kind="result"),
    ):
        with pytest.raises(
            KittiFormatError, match=rf"data/000001\.txt:2: inverted 2D box.*{axis}1"
        ):
            load()
    cli = CliRunner().invoke(main, ["kitti", str(gt), str(res)])
    _one_line_error(cli, f"{res / '000001.txt'}:2: inverted 2D box")


@pytest.mark.parametrize("axis", sorted(INVERTED))
def test_inverted_label_box_is_an_error_not_a_missing_class(tmp_path: Path, axis: str) -> None:
    gt, res = _folders(tmp_path)
    (gt / "000000.txt").write_text(f"{LABEL}\n\n{LABEL.replace(BOX, INVERTED[axis])}\n")
    with pytest.raises(KittiFormatError, match=r"label_2/000000\.txt:3: inverted 2D box"):
        load_kitti_dirs(gt, res)
    cli = CliRunner().invoke(main, ["kitti", str(gt), str(res)])
    line = _one_line_error(cli, f"{gt / '000000.txt'}:3: inverted 2D box")
    assert "no ground-truth objects" not in line


def test_degenerate_and_not_given_boxes_stay_valid(tmp_path: Path) -> None:
    gt, res = _folders(tmp_path)
    flat = RESULT.replace(BOX, "100.00 150.00 100.00 250.00")
    not_given = RESULT.replace(BOX, "-1.00 -1.00 -1.00 -1.00")
    (res / "000000.txt").write_text(f"{flat}\n{not_given}\n")
    assert len(load_kitti_dirs(gt, res).dt[0]) == 2


# 4. two files naming one frame ---------------------------------------------------------


@pytest.mark.parametrize("which", ["gt", "result"])
def test_two_files_naming_one_frame_are_an_error(tmp_path: Path, which: str) -> None:
    gt, res = _folders(tmp_path, frames=4)
    folder = gt if which == "gt" else res
    shutil.copy(folder / "000003.txt", folder / "3.txt")
    with pytest.raises(KittiFormatError, match=r"'3\.txt' and '000003\.txt' name the same frame"):
        load_kitti_dirs(gt, res)
    split = tmp_path / "val.txt"
    split.write_text("3\n")
    with pytest.raises(KittiFormatError, match="name the same frame"):
        load_kitti_dirs(gt, res, split=split)
    cli = CliRunner().invoke(main, ["kitti", str(gt), str(res)])
    _one_line_error(cli, str(folder), "'3.txt'", "'000003.txt'")


def test_unpadded_frame_names_alone_stay_valid(tmp_path: Path) -> None:
    gt, res = _folders(tmp_path, frames=0)
    for name in ("3", "12", "a3"):
        (gt / f"{name}.txt").write_text(LABEL + "\n")
        (res / f"{name}.txt").write_text(RESULT + "\n")
    loaded = load_kitti_dirs(gt, res)
    assert loaded.frame_ids == ["12", "3", "a3"] and loaded.missing_results == []


def test_a_result_file_named_by_number_is_its_frame(tmp_path: Path) -> None:
    """``3.txt`` holds frame 000003's results, as a split's ``3`` names it: it is read, not
    counted as a frame without detections (with a split, the error said no file named it)."""
    gt, res = _folders(tmp_path, frames=4)
    for i in (1, 3):
        (res / f"{i:06d}.txt").rename(res / f"{i}.txt")
    loaded = load_kitti_dirs(gt, res)
    assert loaded.missing_results == [] and [len(d) for d in loaded.dt] == [1, 1, 1, 1]
    split = tmp_path / "val.txt"
    split.write_text("3\n")
    assert [len(d) for d in load_kitti_dirs(gt, res, split=split).dt] == [1]
    renamed = evaluate_kitti(gt, res).ap["Car"]["bbox"].r40
    for i in (1, 3):
        (res / f"{i}.txt").rename(res / f"{i:06d}.txt")
    assert renamed == evaluate_kitti(gt, res).ap["Car"]["bbox"].r40


def test_numbered_result_files_in_data_are_found_beside_another_txt(tmp_path: Path) -> None:
    """``OUT/notes.txt`` beside ``OUT/data/0.txt``: the results are data/'s (the folder was
    chosen by exact names, and every frame counted as without detections); ``OUT/3.txt``
    beside ``OUT/data/000003.txt`` is ambiguous, as ``OUT/000003.txt`` is."""
    gt, res = _folders(tmp_path, frames=4)
    for i in range(4):
        (res / f"{i:06d}.txt").rename(res / f"{i}.txt")
    (res.parent / "notes.txt").write_text("my notes\n")
    loaded = load_kitti_dirs(gt, res.parent)
    assert loaded.missing_results == [] and [len(d) for d in loaded.dt] == [1, 1, 1, 1]
    (res.parent / "3.txt").write_text(RESULT + "\n")
    with pytest.raises(KittiFormatError, match="ambiguous result folder"):
        load_kitti_dirs(gt, res.parent)
