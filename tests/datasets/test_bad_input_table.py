"""Bad input, case by case: one line naming the file and the problem, never a traceback or a
silently wrong number (issue 12). Each case edits a copy of a small synthetic set."""

from __future__ import annotations

import io
import json
import os
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from pypcd4 import Encoding, PointCloud

from cod_core.errors import CodInputError
from cod_datasets.dair import DairV2XIDataset
from cod_datasets.fileio import read_image_rgb
from cod_datasets.kitti import KittiDataset
from cod_datasets.pcd import read_pcd


def _make_directory(path: Path) -> None:
    path.unlink()
    path.mkdir()


def _make_loop(path: Path) -> None:
    path.unlink()
    path.symlink_to(path)


def _make_dangling(path: Path) -> None:
    path.unlink()
    path.symlink_to(path.with_name("gone"))


def _make_fifo(path: Path) -> None:
    path.unlink()
    os.mkfifo(path)


_NOT_A_FILE: dict[str, tuple[Callable[[Path], None], str]] = {
    "directory": (_make_directory, "is a directory, not a file"),
    "loop": (_make_loop, "symbolic link loop"),
    "dangling": (_make_dangling, "dangling symbolic link"),
    "fifo": (_make_fifo, "not a regular file"),
}


def _assert_one_line(exc: pytest.ExceptionInfo, path: Path, message: str) -> None:
    text = str(exc.value)
    assert "\n" not in text, text
    assert text.startswith(str(path)), text
    assert message in text, text


@pytest.mark.parametrize("kind", sorted(_NOT_A_FILE))
@pytest.mark.parametrize(
    "folder,name", [("velodyne", "bin"), ("image_2", "png"), ("calib", "txt"), ("label_2", "txt")]
)
def test_kitti_path_that_is_not_a_regular_file(kitti_copy, folder, name, kind):
    path = kitti_copy / "training" / folder / f"000000.{name}"
    make, message = _NOT_A_FILE[kind]
    make(path)
    with pytest.raises(CodInputError) as exc:
        KittiDataset(kitti_copy, "train").load("000000")
    _assert_one_line(exc, path, message)


@pytest.mark.parametrize("kind", sorted(_NOT_A_FILE))
@pytest.mark.parametrize(
    "relative",
    [
        "velodyne/000000.pcd",
        "image/000000.jpg",
        "label/virtuallidar/000000.json",
        "calib/camera_intrinsic/000000.json",
        "calib/virtuallidar_to_camera/000000.json",
    ],
)
def test_dair_path_that_is_not_a_regular_file(dair_copy, relative, kind):
    path = dair_copy / relative
    make, message = _NOT_A_FILE[kind]
    make(path)
    with pytest.raises(CodInputError) as exc:
        DairV2XIDataset(dair_copy, "train").load("000000")
    text = str(exc.value)
    assert "\n" not in text and str(path) in text, text
    # The calibration reader (cod-core) says it in its own words for the loop and directory.
    assert message in text or "calibration" in text, text


def test_kitti_split_list_not_utf8(kitti_copy):
    path = kitti_copy / "ImageSets" / "train.txt"
    path.write_bytes(b"000000\n\xff\xfe0001\n")
    with pytest.raises(CodInputError) as exc:
        KittiDataset(kitti_copy, "train")
    _assert_one_line(exc, path, "not UTF-8 text")


def test_kitti_split_list_with_bom_keeps_its_first_id(kitti_copy):
    path = kitti_copy / "ImageSets" / "train.txt"
    path.write_bytes(b"\xef\xbb\xbf000000\n000001\n")
    assert KittiDataset(kitti_copy, "train").frame_ids == ["000000", "000001"]


def test_kitti_split_list_that_is_a_directory(kitti_copy):
    path = kitti_copy / "ImageSets" / "train.txt"
    _make_directory(path)
    with pytest.raises(CodInputError) as exc:
        KittiDataset(kitti_copy, "train")
    _assert_one_line(exc, path, "is a directory")


@pytest.mark.parametrize(
    "content,message",
    [
        ('{"train": "000000"}', "split 'train' is not a list of frame ids (got str)"),
        ('{"train": 3}', "split 'train' is not a list of frame ids (got int)"),
        ('{"train": [["000000"]]}', "split 'train': entry 0 is a list, not a frame id"),
        ('{"train": ["000000", 3.0]}', "split 'train': entry 1 is a number (3.0), not a frame id"),
        ('["000000"]', "expected a JSON object of split name -> list of frame ids, got list"),
        ('{"train": ["000000"], "train": []}', "key 'train' given twice"),
        (b'{"train": ["\xff"]}', "not UTF-8 text"),
    ],
    ids=["string", "number", "nested", "float-entry", "list", "duplicate", "not-utf8"],
)
def test_dair_split_data_json(dair_copy, content, message):
    path = dair_copy / "split_data.json"
    path.write_bytes(content if isinstance(content, bytes) else content.encode())
    with pytest.raises(CodInputError) as exc:
        DairV2XIDataset(dair_copy, "train")
    _assert_one_line(exc, path, message)


@pytest.mark.parametrize(
    "edit,message",
    [
        (lambda info: info + info, "frame '000000' listed twice (entries 0 and 1)"),
        (lambda info: [{**info[0], "pointcloud_path": 7}], "'pointcloud_path' is not a path"),
        (lambda info: [{**info[0], "image_path": None}], "'image_path' is not a path string"),
        (lambda info: {"frames": info}, "expected a JSON list of frames"),
    ],
    ids=["duplicate-frame", "number-path", "null-path", "object"],
)
def test_dair_data_info(dair_copy, edit, message):
    path = dair_copy / "data_info.json"
    path.write_text(json.dumps(edit(json.loads(path.read_text()))))
    with pytest.raises(CodInputError) as exc:
        DairV2XIDataset(dair_copy, "train")
    _assert_one_line(exc, path, message)


def test_dair_split_list_not_utf8(dair_copy):
    (dair_copy / "split_data.json").unlink()
    listing = dair_copy / "ImageSets" / "train.txt"
    listing.parent.mkdir()
    listing.write_bytes(b"\xff000000\n")
    with pytest.raises(CodInputError) as exc:
        DairV2XIDataset(dair_copy, "train")
    _assert_one_line(exc, listing, "not UTF-8 text")


def _edit_first_object(path: Path, key: str, value: object) -> None:
    objects = json.loads(path.read_text())
    first = objects[0]
    section, _, field = key.partition(".")
    if field:
        first[section][field] = value
    else:
        first[key] = value
    path.write_text(json.dumps(objects))


@pytest.mark.parametrize(
    "key,value,message",
    [
        ("3d_location.x", 1e300, "3d_location.x (1e+300) is too large for float32"),
        ("3d_location.x", "1e300", "3d_location.x (1e+300) is too large for float32"),
        ("3d_dimensions.l", -1e39, "3d_dimensions.l (-1e+39) is too large for float32"),
        ("rotation", "nan", "rotation is NaN or infinite"),
    ],
)
def test_dair_label_values_checked_after_the_float32_cast(dair_copy, key, value, message):
    path = dair_copy / "label" / "virtuallidar" / "000000.json"
    _edit_first_object(path, key, value)
    with pytest.raises(CodInputError) as exc:
        DairV2XIDataset(dair_copy, "train").load("000000")
    _assert_one_line(exc, path, message)


def test_dair_label_key_given_twice(dair_copy):
    path = dair_copy / "label" / "virtuallidar" / "000000.json"
    text = path.read_text().replace('"rotation":', '"rotation": 0.5, "rotation":', 1)
    path.write_text(text)
    with pytest.raises(CodInputError) as exc:
        DairV2XIDataset(dair_copy, "train").load("000000")
    _assert_one_line(exc, path, "key 'rotation' given twice")


# ---------------------------------------------------------------------------- PCD


def _pcd_bytes(points: np.ndarray, encoding: Encoding) -> bytes:
    buffer = io.BytesIO()
    PointCloud.from_xyzi_points(points).save(buffer, encoding=encoding)
    return buffer.getvalue()


def _cloud(n: int = 100) -> np.ndarray:
    return np.arange(4 * n, dtype=np.float32).reshape(n, 4) / 7


def _promise_more(raw: bytes) -> bytes:
    return raw.replace(b"WIDTH 100", b"WIDTH 150").replace(b"POINTS 100", b"POINTS 150")


def _cut_data(raw: bytes) -> bytes:
    head, sep, data = raw.partition(b"DATA ")
    line, newline, body = data.partition(b"\n")
    return head + sep + line + newline + body[: len(body) // 2]


@pytest.mark.parametrize(
    "encoding,edit,message",
    [
        (Encoding.ASCII, _promise_more, "promises POINTS 150 but the ascii data holds 100 lines"),
        (Encoding.BINARY, _promise_more, "promises POINTS 150 but the binary data holds 100"),
        (
            Encoding.BINARY_COMPRESSED,
            _promise_more,
            "promises POINTS 150 but the binary_compressed data holds 100 points",
        ),
        (Encoding.ASCII, _cut_data, "promises POINTS 100 but the ascii data holds 5"),
        (Encoding.BINARY, _cut_data, "promises POINTS 100 but the binary data holds 50"),
        (Encoding.BINARY_COMPRESSED, _cut_data, "promises POINTS 100 but the binary_compressed"),
        (
            Encoding.BINARY,
            lambda raw: raw.replace(b"WIDTH 100", b"WIDTH 50"),
            "WIDTH x HEIGHT = 50 x 1 = 50 but POINTS = 100",
        ),
        (
            Encoding.BINARY,
            lambda raw: raw.replace(b"POINTS 100", b"POINTS 50").replace(b"WIDTH 100", b"WIDTH 50"),
            "promises POINTS 50 but the binary data holds 100",
        ),
    ],
    ids=[
        "ascii-more",
        "binary-more",
        "lzf-more",
        "ascii-cut",
        "binary-cut",
        "lzf-cut",
        "width-height",
        "binary-extra",
    ],
)
def test_pcd_header_disagrees_with_data(tmp_path, encoding, edit, message):
    path = tmp_path / "cloud.pcd"
    path.write_bytes(edit(_pcd_bytes(_cloud(), encoding)))
    with pytest.raises(CodInputError) as exc:
        read_pcd(path)
    _assert_one_line(exc, path, message)


def _float64_pcd(path: Path, x: float) -> None:
    data = np.zeros((3, 4), np.float64)
    data[1, 0] = x
    PointCloud.from_points(data, ("x", "y", "z", "intensity"), (np.float64,) * 4).save(
        path, encoding=Encoding.BINARY
    )


@pytest.mark.parametrize("drop_invalid", [False, True])
def test_pcd_value_too_large_for_float32(tmp_path, drop_invalid):
    path = tmp_path / "big.pcd"
    _float64_pcd(path, 1e300)
    with pytest.raises(CodInputError) as exc:
        read_pcd(path, drop_invalid=drop_invalid)
    _assert_one_line(exc, path, "(1e+300) is too large for float32")


def test_pcd_float64_within_float32_reads(tmp_path):
    path = tmp_path / "ok.pcd"
    _float64_pcd(path, 123.25)
    points, _ = read_pcd(path)
    assert points.dtype == np.float32 and points[1, 0] == 123.25


# ---------------------------------------------------------------------------- images


def test_corrupt_png_is_one_line_and_libpng_stays_quiet(tmp_path, capfd):
    import cv2

    _ok, png = cv2.imencode(".png", np.full((30, 40, 3), 90, np.uint8))
    raw = bytearray(png.tobytes())
    at = raw.find(b"IDAT")
    raw[at + 10] ^= 0xFF  # the compressed stream breaks: libpng prints an error line
    path = tmp_path / "broken.png"
    path.write_bytes(bytes(raw))
    with pytest.raises(CodInputError) as exc:
        read_image_rgb(path)
    _assert_one_line(exc, path, "not a readable image")
    assert "libpng" in str(exc.value)
    captured = capfd.readouterr()
    assert "libpng" not in captured.err and "libpng" not in captured.out
