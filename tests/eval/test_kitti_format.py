"""KITTI label/result IO: parsing, writing, folders, split files, and clear errors."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

from cod_eval import (
    KittiFormatError,
    KittiObjects,
    evaluate_kitti,
    format_kitti_lines,
    read_kitti_file,
    read_split,
    write_kitti_file,
)
from cod_eval.kitti_dirs import NoResultsWarning, load_kitti_dirs

LABEL = "Car 0.00 0 -1.57 100.00 150.00 200.00 250.00 1.50 1.60 3.90 1.00 1.70 20.00 -1.60"
RESULT = LABEL + " 0.9000"
DONTCARE = "DontCare -1 -1 -10 1.0 2.0 30.0 40.0 -1 -1 -1 -1000 -1000 -1000 -10"


def _write(path: Path, text: str | bytes) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text)
    return path


def test_label_fields_land_in_the_right_arrays(tmp_path: Path) -> None:
    path = _write(tmp_path / "000007.txt", LABEL + "\n" + DONTCARE + "\n")
    objs = read_kitti_file(path, kind="label")
    assert objs.frame_id == "000007"
    assert list(objs.names) == ["Car", "DontCare"]
    assert objs.score is None
    np.testing.assert_array_equal(objs.bbox[0], [100, 150, 200, 250])
    np.testing.assert_array_equal(objs.dimensions[0], [1.5, 1.6, 3.9])  # h, w, l
    np.testing.assert_array_equal(objs.location[0], [1.0, 1.7, 20.0])
    assert objs.rotation_y[0] == -1.6 and objs.alpha[0] == -1.57
    assert objs.occlusion.dtype == np.int64 and objs.occlusion[1] == -1
    np.testing.assert_array_equal(objs.boxes3d_camera[0], [1.0, 1.7, 20.0, 1.5, 1.6, 3.9, -1.6])


def test_result_has_score_and_roundtrips_through_the_writer(tmp_path: Path) -> None:
    path = _write(tmp_path / "a.txt", RESULT + "\n\n" + RESULT.replace("0.9000", "0.1234") + "\n")
    objs = read_kitti_file(path, kind="result")
    np.testing.assert_array_equal(objs.score, [0.9, 0.1234])
    again = tmp_path / "b.txt"
    write_kitti_file(again, objs)
    back = read_kitti_file(again, kind="result")
    for name in ("bbox", "dimensions", "location", "rotation_y", "alpha", "score"):
        np.testing.assert_allclose(getattr(back, name), getattr(objs, name))
    assert not list(tmp_path.glob(".*.tmp")), "atomic write left a temporary file"


def test_empty_file_is_a_frame_without_objects(tmp_path: Path) -> None:
    objs = read_kitti_file(_write(tmp_path / "x.txt", ""), kind="result")
    assert len(objs) == 0 and objs.bbox.shape == (0, 4) and objs.score.shape == (0,)
    assert format_kitti_lines(objs) == ""


@pytest.mark.parametrize(
    ("line", "kind", "expected"),
    [
        (LABEL + " 0.5", "label", "expected 15 columns"),
        (LABEL, "result", "expected 16 columns"),
        (RESULT.replace("0.9000", "high"), "result", "column 16 (score) is not a number: 'high'"),
        (RESULT.replace("0.9000", "nan"), "result", "column 16 (score)"),
        (RESULT.replace("100.00", "NaN"), "result", "column 5 (bbox x1)"),
        (RESULT.replace("20.00", "inf"), "result", "not a finite number"),
        (RESULT.replace("1.60 3.90", "-1.60 3.90"), "result", "negative box size"),
        # float() reads "2_00.00" as 200.0: a silently different box, not a number here
        (RESULT.replace("200.00", "2_00.00"), "result", "column 7 (bbox x2) is not a number"),
        (RESULT.replace("0.9000", "9_0.9"), "result", "column 16 (score) is not a number"),
        (
            "Person_sitting" + LABEL.removeprefix("Car").replace("1.60", "1_60"),
            "label",
            "column 10",
        ),
        # full-width digits: float() reads them, C's sscanf would not
        (RESULT.replace("200.00", "２００.００"), "result", "column 7 (bbox x2) is not a number"),
    ],
)
def test_malformed_line_names_file_and_line(
    tmp_path: Path, line: str, kind: str, expected: str
) -> None:
    good = RESULT if kind == "result" else LABEL
    path = _write(tmp_path / "000003.txt", f"{good}\n{good}\n{line}\n")
    with pytest.raises(KittiFormatError) as info:
        read_kitti_file(path, kind=kind)  # type: ignore[arg-type]
    message = str(info.value)
    assert message.startswith(f"{path}:3: ")
    assert expected in message
    assert "\n" not in message


def test_not_given_sizes_are_accepted(tmp_path: Path) -> None:
    objs = read_kitti_file(_write(tmp_path / "d.txt", DONTCARE + "\n"), kind="label")
    np.testing.assert_array_equal(objs.dimensions[0], [-1, -1, -1])


def test_non_utf8_label_file_is_a_clear_error(tmp_path: Path) -> None:
    path = _write(tmp_path / "000001.txt", LABEL.encode() + b"\n\xff\xfe Car\n")
    with pytest.raises(KittiFormatError, match="not a UTF-8 text file"):
        read_kitti_file(path, kind="label")


def test_objects_check_shapes() -> None:
    with pytest.raises(ValueError, match="bbox has shape"):
        KittiObjects(
            frame_id="f",
            names=["Car"],
            truncation=[0.0],
            occlusion=[0],
            alpha=[0.0],
            bbox=[[0, 0, 1]],
            dimensions=[[1, 1, 1]],
            location=[[0, 0, 0]],
            rotation_y=[0.0],
        )


def _folders(tmp_path: Path, frames: dict[str, tuple[str, str | None]]) -> tuple[Path, Path]:
    gt, res = tmp_path / "label_2", tmp_path / "out" / "data"
    gt.mkdir(parents=True)
    res.mkdir(parents=True)
    for fid, (label, result) in frames.items():
        _write(gt / f"{fid}.txt", label)
        if result is not None:
            _write(res / f"{fid}.txt", result)
    return gt, tmp_path / "out"


def test_missing_result_files_are_counted_once(tmp_path: Path) -> None:
    gt, out = _folders(
        tmp_path,
        {
            "000000": (LABEL + "\n", RESULT + "\n"),
            "000001": (LABEL + "\n", None),
            "000002": ("", None),
        },
    )
    loaded = load_kitti_dirs(gt, out)  # out/ has no .txt, so out/data/ is used
    assert loaded.frame_ids == ["000000", "000001", "000002"]
    assert loaded.missing_results == ["000001", "000002"]
    assert len(loaded.messages) == 1 and "2 of 3 frames have no result file" in loaded.messages[0]
    assert len(loaded.dt[1]) == 0 and loaded.dt[1].score is not None


def test_empty_result_dir_warns_and_gives_zero_ap(tmp_path: Path) -> None:
    gt, out = _folders(tmp_path, {"000000": (LABEL + "\n", None)})
    with pytest.warns(NoResultsWarning, match="no result files"):
        result = evaluate_kitti(gt, out)
    for metric in ("bbox", "bev", "3d", "aos"):
        assert result.ap["Car"][metric].r40 == [0.0, 0.0, 0.0]
        assert result.ap["Car"][metric].r11 == [0.0, 0.0, 0.0]
    assert result.frames_without_results == 1
    assert any("no result files" in m for m in result.messages)


def test_split_file_selects_frames(tmp_path: Path) -> None:
    gt, out = _folders(tmp_path, {f"{i:06d}": (LABEL + "\n", RESULT + "\n") for i in range(4)})
    split = _write(tmp_path / "val.txt", "000003\n# comment\n\n1\n")
    assert read_split(split) == ["000003", "1"]
    loaded = load_kitti_dirs(gt, out, split=split)
    assert loaded.frame_ids == ["000003", "000001"]


def test_split_with_unknown_frame_is_an_error(tmp_path: Path) -> None:
    gt, out = _folders(tmp_path, {"000000": (LABEL + "\n", None)})
    split = _write(tmp_path / "val.txt", "000000\n000042\n")
    with pytest.raises(KittiFormatError, match="000042"), pytest.warns(NoResultsWarning):
        load_kitti_dirs(gt, out, split=split)


def test_missing_folders_are_clear_errors(tmp_path: Path) -> None:
    with pytest.raises(KittiFormatError, match="ground-truth label folder not found"):
        load_kitti_dirs(tmp_path / "nope", tmp_path)
    gt, _ = _folders(tmp_path, {"000000": (LABEL + "\n", None)})
    with pytest.raises(KittiFormatError, match="result folder not found"):
        load_kitti_dirs(gt, tmp_path / "nothing")
    empty = tmp_path / "empty_gt"
    empty.mkdir()
    with pytest.raises(KittiFormatError, match="no label files"):
        load_kitti_dirs(empty, tmp_path)


def test_malformed_result_in_folder_names_the_file(tmp_path: Path) -> None:
    gt, out = _folders(tmp_path, {"000000": (LABEL + "\n", RESULT.replace("0.9000", "x") + "\n")})
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(KittiFormatError, match=r"000000\.txt:1: column 16 \(score\)"):
            load_kitti_dirs(gt, out)


@pytest.mark.parametrize(
    "bad",
    [
        RESULT + " " + RESULT,  # two records on one line
        RESULT + " 0.5\n" + " ".join(RESULT.split()[:-1]),  # 17 then 15 columns
        RESULT.replace("Car", "nan", 1) + " 1\n" + " ".join(RESULT.split()[:-1]),
    ],
)
def test_misaligned_lines_in_a_folder_are_reported(tmp_path: Path, bad: str) -> None:
    """The folder loader tokenizes whole files; a shifted line must still be an error."""
    gt, out = _folders(
        tmp_path,
        {"000000": (LABEL + "\n", RESULT + "\n"), "000001": (LABEL + "\n", bad + "\n")},
    )
    with pytest.raises(KittiFormatError, match=r"000001\.txt:\d: expected 16 columns"):
        load_kitti_dirs(gt, out)


def test_folder_loader_equals_single_file_reader(shared_dir: Path) -> None:
    fixture = shared_dir / "fixtures" / "kitti_eval"
    loaded = load_kitti_dirs(fixture / "label_2", fixture / "results")
    for k in (0, 17, 299):
        fid = loaded.frame_ids[k]
        for objs, path, kind in (
            (loaded.gt[k], fixture / "label_2" / f"{fid}.txt", "label"),
            (loaded.dt[k], fixture / "results" / "data" / f"{fid}.txt", "result"),
        ):
            ref = read_kitti_file(path, kind=kind)  # type: ignore[arg-type]
            assert list(objs.names) == list(ref.names)
            for name in ("truncation", "occlusion", "alpha", "bbox", "dimensions", "location"):
                np.testing.assert_array_equal(getattr(objs, name), getattr(ref, name))


def test_folder_loader_skips_blank_lines(tmp_path: Path) -> None:
    gt, out = _folders(
        tmp_path, {"000000": ("\n" + LABEL + "\n  \n", RESULT + "\n\n \t\n" + RESULT)}
    )
    loaded = load_kitti_dirs(gt, out)
    assert len(loaded.gt[0]) == 1 and len(loaded.dt[0]) == 2


def _objects(**overrides):
    fields = dict(
        frame_id="f",
        names=["Car"],
        truncation=[0.0],
        occlusion=[0],
        alpha=[0.0],
        bbox=[[0, 0, 10, 50]],
        dimensions=[[1.5, 1.6, 3.9]],
        location=[[0, 1.7, 20]],
        rotation_y=[0.0],
    )
    fields.update(overrides)
    return KittiObjects(**fields)


def test_in_memory_objects_reject_bad_values() -> None:
    with pytest.raises(ValueError, match="bbox contains NaN"):
        _objects(bbox=[[0, float("nan"), 10, 50]])
    with pytest.raises(ValueError, match="negative box size"):
        _objects(dimensions=[[1.5, -1.6, 3.9]])
    with pytest.raises(ValueError, match="score contains NaN"):
        _objects(score=[float("nan")])
    with pytest.raises(ValueError, match=r"ground truth .* needs truncation"):
        _objects(truncation=None)


def test_result_objects_may_leave_out_truncation_and_occlusion() -> None:
    objs = _objects(truncation=None, occlusion=None, score=[0.5])
    assert objs.truncation.tolist() == [-1.0] and objs.occlusion.tolist() == [-1]
    assert objs.occlusion.dtype == np.int64
