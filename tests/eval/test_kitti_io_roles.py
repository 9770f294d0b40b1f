"""The KITTI IO split by role (issue 12): old import paths still work, the writer writes
what the reader reads (exactly, on request), errors carry their parts, one atomic writer."""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np
import pytest

import cod_eval
from cod_eval import kitti_format
from cod_eval.atomic import write_bytes_atomic
from cod_eval.kitti_columns import KittiFormatError
from cod_eval.kitti_dirs import load_kitti_dirs
from cod_eval.kitti_objects import KittiObjects
from cod_eval.kitti_reader import parse_kitti_text, read_kitti_file
from cod_eval.kitti_writer import format_kitti_lines, write_kitti_file

PACKAGE = Path(cod_eval.__file__).parent


def test_kitti_format_re_exports_the_role_modules() -> None:
    assert kitti_format.KittiObjects is KittiObjects is cod_eval.KittiObjects
    assert kitti_format.KittiFormatError is KittiFormatError is cod_eval.KittiFormatError
    assert kitti_format.parse_kitti_text is parse_kitti_text
    assert kitti_format.read_kitti_file is read_kitti_file is cod_eval.read_kitti_file
    assert kitti_format.format_kitti_lines is format_kitti_lines is cod_eval.format_kitti_lines
    assert kitti_format.write_kitti_file is write_kitti_file is cod_eval.write_kitti_file


@pytest.mark.parametrize("module", sorted(p.name for p in PACKAGE.glob("*.py")))
def test_modules_stay_under_400_lines(module: str) -> None:
    assert len((PACKAGE / module).read_text().splitlines()) <= 400


def test_exact_writer_reads_back_to_the_same_floats(shared_dir: Path, tmp_path: Path) -> None:
    root = shared_dir / "fixtures" / "kitti_eval"
    loaded = load_kitti_dirs(root / "label_2", root / "results")
    for frame in loaded.dt[:40] + loaded.gt[:40]:
        kind = "label" if frame.score is None else "result"
        jittered = KittiObjects(
            frame_id=frame.frame_id,
            names=frame.names,
            truncation=frame.truncation,
            occlusion=frame.occlusion,
            alpha=frame.alpha + 1e-7,
            bbox=frame.bbox + 1.0 / 3.0,
            dimensions=np.where(frame.dimensions == -1, -1, frame.dimensions + 1e-9),
            location=frame.location * (1 + 1e-12),
            rotation_y=frame.rotation_y,
            score=None if frame.score is None else frame.score / 3.0,
        )
        path = write_kitti_file(tmp_path / f"{kind}_{frame.frame_id}.txt", jittered, exact=True)
        back = read_kitti_file(path, kind=kind)
        for name in ("truncation", "occlusion", "alpha", "bbox", "dimensions", "location"):
            np.testing.assert_array_equal(getattr(back, name), getattr(jittered, name))
        if kind == "result":
            np.testing.assert_array_equal(back.score, jittered.score)
        rounded = read_kitti_file(write_kitti_file(tmp_path / "r.txt", jittered), kind=kind)
        np.testing.assert_allclose(rounded.bbox, jittered.bbox, atol=0.005)


@pytest.mark.parametrize("name", ["Two words", "", " Car"])
def test_writer_refuses_a_name_that_is_not_one_word(name: str) -> None:
    objects = KittiObjects(
        frame_id="f",
        names=[name],
        truncation=[0.0],
        occlusion=[0],
        alpha=[0.0],
        bbox=[[0, 0, 10, 10]],
        dimensions=[[1, 1, 1]],
        location=[[0, 0, 10]],
        rotation_y=[0.0],
    )
    with pytest.raises(ValueError, match="one word"):
        format_kitti_lines(objects)


def test_line_errors_carry_their_parts_and_pickle() -> None:
    with pytest.raises(KittiFormatError) as info:
        parse_kitti_text("Car 0 0 0 1 2 3\n", path="a/000001.txt", kind="label")
    err = info.value
    assert (err.path, err.line, err.found_columns) == ("a/000001.txt", 1, 7)
    assert str(err) == "a/000001.txt:1: expected 15 columns (KITTI label format), found 7"
    again = pickle.loads(pickle.dumps(err))
    assert str(again) == str(err) and again.found_columns == 7
    with pytest.raises(KittiFormatError) as info:
        parse_kitti_text("Car 0 0 x" + " 1" * 11 + "\n", path="b.txt", kind="label")
    assert info.value.bad_token == "x" and info.value.line == 1


def test_atomic_writer_takes_arrays(tmp_path: Path) -> None:
    data = np.arange(6, dtype="<f4").reshape(2, 3)
    path = write_bytes_atomic(tmp_path / "sub" / "a.bin", data)
    np.testing.assert_array_equal(np.fromfile(path, "<f4").reshape(2, 3), data)
