"""One parser, one writer (issue 12): the dataset's KITTI label reader accepts and rejects
exactly the lines cod-eval does, and the synthetic writer writes with cod-eval's writer."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from cod_core.errors import CodInputError
from cod_datasets.kitti import KittiDataset
from cod_datasets.labels import parse_kitti_label_text, read_kitti_label
from cod_datasets.synthetic.labels import FrameLabels, ObjectLabel, kitti_label_text
from cod_eval.kitti_columns import KittiFormatError
from cod_eval.kitti_reader import parse_kitti_text, read_kitti_file

CAR = "Car 0.00 0 -1.57 100.00 150.00 200.00 250.00 1.50 1.60 3.90 1.00 1.70 20.00 -1.60"
DONTCARE = "DontCare -1 -1 -10 1.0 2.0 30.0 40.0 -1 -1 -1 -1000 -1000 -1000 -10"

LINES = {
    "car": CAR,
    "dontcare": DONTCARE,
    "with score": CAR + " 0.87",
    "tabs": CAR.replace(" ", "\t"),
    "negative width": CAR.replace("1.60 3.90", "-1.60 3.90"),
    "sizes -1 -1 -1 on a car": CAR.replace("1.50 1.60 3.90", "-1 -1 -1"),
    "one size -1": CAR.replace("1.50 1.60", "-1 1.60"),
    "location 1e300": CAR.replace("1.00 1.70", "1e300 1.70"),
    "alpha nan": CAR.replace("-1.57", "nan"),
    "bbox inf": CAR.replace("100.00", "inf"),
    "non-numeric": CAR.replace("-1.57", "x"),
    "seven columns": "Car 0.00 0 1.0 10 20 30",
    "seventeen columns": CAR + " 0.5 0.5",
    "merged lines": CAR + " " + CAR,
}


def _eval_accepts(text: str) -> bool:
    first = next(line for line in text.splitlines() if line.strip())
    kind = "result" if len(first.split()) == 16 else "label"
    try:
        parse_kitti_text(text, path="x.txt", kind=kind)
    except KittiFormatError:
        return False
    return True


def _dataset_accepts(text: str) -> bool:
    try:
        parse_kitti_label_text(text, source="x.txt")
    except CodInputError as err:
        assert "\n" not in str(err) and str(err).startswith("x.txt: line ")
        return False
    return True


@pytest.mark.parametrize("case", sorted(LINES))
def test_dataset_and_eval_accept_the_same_lines(case: str) -> None:
    text = f"{CAR}\n{LINES[case]}\n\n" if "score" not in case else f"{LINES[case]}\n"
    assert _dataset_accepts(text) == _eval_accepts(text)


@pytest.mark.parametrize("case", ["negative width", "one size -1", "location 1e300"])
def test_lines_the_dataset_used_to_accept_are_rejected(case: str) -> None:
    with pytest.raises(CodInputError, match=r"x\.txt: line 2"):
        parse_kitti_label_text(f"{CAR}\n{LINES[case]}\n", source="x.txt")


def test_one_format_per_file() -> None:
    with pytest.raises(CodInputError, match="line 2 has 15 columns but the first line has 16"):
        parse_kitti_label_text(f"{CAR} 0.5\n{CAR}\n", source="x.txt")


def test_byte_order_mark_keeps_the_first_object(tmp_path: Path) -> None:
    path = tmp_path / "000000.txt"
    path.write_text("\ufeff" + CAR + "\n" + DONTCARE + "\n", encoding="utf-8")
    rows = read_kitti_label(path)
    assert rows.names == ["Car"] and rows.dontcare.shape == (1, 4)
    np.testing.assert_allclose(rows.dimensions[0], [1.5, 1.6, 3.9])


def test_real_labels_read_as_cod_eval_reads_them(kitti_samples: Path) -> None:
    for path in sorted((kitti_samples / "training" / "label_2").glob("*.txt")):
        rows = read_kitti_label(path)
        ref = read_kitti_file(path, kind="label")
        keep = ref.names != "DontCare"
        assert rows.names == list(ref.names[keep])
        np.testing.assert_array_equal(rows.location, ref.location[keep])
        np.testing.assert_array_equal(rows.dimensions, ref.dimensions[keep])
        np.testing.assert_array_equal(rows.boxes2d, ref.bbox[keep].astype(np.float32))
        np.testing.assert_array_equal(rows.dontcare, ref.bbox[~keep].astype(np.float32))


def test_box_beyond_float32_after_the_lidar_transform(synthetic_kitti: Path, tmp_path: Path):
    root = tmp_path / "k"
    shutil.copytree(synthetic_kitti, root)
    path = root / "training" / "label_2" / "000000.txt"
    # finite as float32 in the file; the centre y - h/2 = -4.5e38 is not
    path.write_text(CAR.replace("1.50 1.60 3.90 1.00 1.70", "3e38 1.60 3.90 1.00 -3e38") + "\n")
    with pytest.raises(CodInputError, match="beyond float32 range in the LiDAR frame") as exc:
        KittiDataset(root, "train").load("000000")
    assert str(exc.value).startswith(str(path))


def _object(**fields) -> ObjectLabel:
    values = dict(
        name="Car",
        truncation=0.123,
        occlusion=1,
        alpha=-1.5678,
        bbox=np.array([10.004, 20.0, 110.0, 95.5]),
        dimensions=np.array([1.5, 1.6, 3.912]),
        location=np.array([2.0, 1.7, 18.345]),
        rotation_y=0.25,
        box_lidar=np.zeros(7),
        lidar_points=120,
        visible_fraction=0.8,
    )
    values.update(fields)
    return ObjectLabel(**values)


def test_synthetic_writer_text_reads_back_through_cod_eval() -> None:
    labels = FrameLabels(
        objects=[_object(), _object(name="Pedestrian", occlusion=0, truncation=0.0)],
        dontcare=np.array([[5.0, 6.0, 25.0, 30.0]]),
    )
    text = kitti_label_text(labels)
    assert all(len(line.split()) == 15 for line in text.splitlines())
    names, values = parse_kitti_text(text, path="synthetic", kind="label")
    assert names == ["Car", "Pedestrian", "DontCare"]
    np.testing.assert_allclose(values[0, 3:7], labels.objects[0].bbox, atol=0.005)
    np.testing.assert_allclose(values[0, 7:10], labels.objects[0].dimensions, atol=0.005)
    np.testing.assert_allclose(values[0, 10:13], labels.objects[0].location, atol=0.005)
    assert values[0, 1] == 1 and values[0, 0] == pytest.approx(0.12)
    np.testing.assert_array_equal(values[2, [0, 1, 2]], [-1, -1, -10])
    np.testing.assert_array_equal(values[2, 3:7], [5, 6, 25, 30])
    np.testing.assert_array_equal(values[2, 7:], [-1, -1, -1, -1000, -1000, -1000, -10])
    assert kitti_label_text(FrameLabels(objects=[], dontcare=np.zeros((0, 4)))) == ""


@pytest.mark.parametrize(
    "bad", [{"location": np.array([np.nan, 1.7, 18.0])}, {"dimensions": np.array([1.5, -1.6, 3.9])}]
)
def test_synthetic_writer_refuses_what_the_reader_would_reject(bad: dict) -> None:
    labels = FrameLabels(objects=[_object(**bad)], dontcare=np.zeros((0, 4)))
    with pytest.raises(ValueError, match=r"NaN or infinity|negative box size"):
        kitti_label_text(labels)
