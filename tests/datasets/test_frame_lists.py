"""Which frames a reader reads: a split list that names a frame twice is an error, a frame list
derived from the folders never drops a frame silently, and a root one level too deep gets a
hint at its parent. Each case edits a copy of a small synthetic set or of the real samples."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from click.testing import CliRunner

from cod_core.errors import CodInputError
from cod_datasets.cli import data
from cod_datasets.dair import DairV2XIDataset
from cod_datasets.kitti import KittiDataset


def _one_line(exc: pytest.ExceptionInfo, path: Path, message: str) -> None:
    text = str(exc.value)
    assert "\n" not in text and str(path) in text and message in text, text


# ---------------------------------------------------------------- a frame listed twice


@pytest.mark.parametrize(
    "listing,message",
    [
        ("000000\n000000\n000001\n", "frame '000000' listed twice (lines 1 and 2)"),
        ("000003\n\n000001\n3\n", "frame 3 listed twice (line 1 as '000003', line 4 as '3')"),
    ],
    ids=["same-id", "same-number"],
)
def test_kitti_split_list_with_a_frame_twice(kitti_copy, listing, message):
    path = kitti_copy / "ImageSets" / "val.txt"
    path.write_text(listing)
    with pytest.raises(CodInputError) as exc:
        KittiDataset(kitti_copy, "val")
    _one_line(exc, path, message)


def test_cli_stats_refuses_a_split_list_with_a_frame_twice(kitti_copy):
    path = kitti_copy / "ImageSets" / "val.txt"
    path.write_text("000000\n000000\n000001\n")
    result = CliRunner().invoke(data, ["stats", str(kitti_copy), "--split", "val"])
    assert result.exit_code == 1, result.output
    assert result.output.strip().count("\n") == 0, result.output
    assert f"{path}: frame '000000' listed twice (lines 1 and 2)" in result.output


def test_dair_split_lists_with_a_frame_twice(dair_copy):
    split_json = dair_copy / "split_data.json"
    split_json.write_text(json.dumps({"train": ["000000", "000000"]}))
    with pytest.raises(CodInputError) as exc:
        DairV2XIDataset(dair_copy, "train")
    _one_line(exc, split_json, "split 'train' lists frame '000000' twice (entries 0 and 1)")
    split_json.write_text(json.dumps({"train": ["000000", 0]}))
    with pytest.raises(CodInputError) as exc:
        DairV2XIDataset(dair_copy, "train")
    _one_line(
        exc, split_json, "split 'train' lists frame 0 twice (entry 0 as '000000', entry 1 as 0)"
    )
    split_json.unlink()
    listing = dair_copy / "ImageSets" / "train.txt"
    listing.parent.mkdir()
    listing.write_text("000000\n000000\n")
    with pytest.raises(CodInputError) as exc:
        DairV2XIDataset(dair_copy, "train")
    _one_line(exc, listing, "frame '000000' listed twice (lines 1 and 2)")


# ---------------------------------------------------------------- frames from the folders


def _without_image_sets(root: Path) -> Path:
    shutil.rmtree(root / "ImageSets")
    return root


@pytest.mark.parametrize(
    "removed,message",
    [
        ("velodyne/000001.bin", "point cloud file not found"),
        ("label_2/000001.txt", "label file not found"),
        ("calib/000001.txt", "calibration file not found"),
        ("image_2/000001.png", "image file not found"),
    ],
)
@pytest.mark.parametrize("split", ["train", "all"])
def test_kitti_frame_list_from_the_folders_never_drops_a_frame(kitti_copy, removed, message, split):
    root = _without_image_sets(kitti_copy)
    path = root / "training" / removed
    path.unlink()
    with pytest.raises(CodInputError) as exc:
        KittiDataset(root, split)
    _one_line(exc, path, message)
    assert "1 of 4 frames" in str(exc.value)


def test_kitti_frame_list_checks_only_what_the_reader_reads(kitti_copy):
    root = _without_image_sets(kitti_copy)
    (root / "training" / "image_2" / "000001.png").unlink()
    assert len(KittiDataset(root, "train", lidar_only=True)) == 4  # the header is optional
    (root / "training" / "label_2" / "000002.txt").unlink()
    assert len(KittiDataset(root, "train", lidar_only=True, labels=False)) == 4
    (root / "training" / "velodyne" / "000003.bin").unlink()
    with pytest.raises(CodInputError, match=r"000003\.bin: point cloud file not found"):
        KittiDataset(root, "train", lidar_only=True, labels=False)


def test_kitti_real_root_without_velodyne_file(kitti_samples, tmp_path):
    root = tmp_path / "kitti"
    shutil.copytree(kitti_samples, root)
    path = root / "training" / "velodyne" / "000001.bin"
    path.unlink()
    result = CliRunner().invoke(data, ["stats", str(root)])
    assert result.exit_code == 1, result.output
    assert result.output.strip().count("\n") == 0, result.output
    assert f"{path}: point cloud file not found" in result.output
    assert "1 of 6 frames" in result.output


def test_dair_frame_list_from_the_folders_never_drops_a_frame(dair_samples, tmp_path):
    root = tmp_path / "dair"
    shutil.copytree(dair_samples, root)
    assert DairV2XIDataset(root, "train", lidar_only=True).frame_ids == ["001366"]
    label = root / "label" / "virtuallidar" / "001367.json"
    label.write_text("[]")
    with pytest.raises(CodInputError) as exc:
        DairV2XIDataset(root, "train", lidar_only=True)
    _one_line(exc, root / "velodyne" / "001367.pcd", "point cloud file not found")
    assert "1 of 2 frames" in str(exc.value)
    assert DairV2XIDataset(root, "test", lidar_only=True).frame_ids == ["001366"]


# ---------------------------------------------------------------- a root one level too deep


def test_kitti_root_one_level_too_deep_hints_at_its_parent(kitti_copy):
    folder = kitti_copy / "training"
    for split in ("val", "all"):
        with pytest.raises(CodInputError) as exc:
            KittiDataset(folder, split)
        _one_line(exc, folder, f"pass its parent {kitti_copy}")
    out = kitti_copy.parent / "frame.png"
    for args in (["show", str(folder), "--frame", "1", "--out", str(out)], ["stats", str(folder)]):
        result = CliRunner().invoke(data, args)
        assert result.exit_code == 1, result.output
        assert result.output.strip().count("\n") == 0, result.output
        assert "training/ or testing/ folder of a KITTI root" in result.output
        assert f"pass its parent {kitti_copy}" in result.output
    with pytest.raises(CodInputError) as exc:
        DairV2XIDataset(folder, "all")
    _one_line(exc, folder, f"pass its parent {kitti_copy}")


def test_point_cloud_folder_as_root_hints_at_the_dataset_root(dair_copy):
    folder = dair_copy / "velodyne"
    result = CliRunner().invoke(data, ["stats", str(folder)])
    assert result.exit_code == 1, result.output
    assert result.output.strip().count("\n") == 0, result.output
    assert "holds point cloud files itself" in result.output


def test_dair_with_split_lists_reads_only_the_split_frames_files(dair_copy):
    """With split lists a test frame without its label does not stop the train split (before,
    the folder check ran over every frame); a train frame's missing label still fails, naming
    the file, when the frame loads."""
    import os

    (dair_copy / "data_info.json").unlink(missing_ok=True)
    for path in list(dair_copy.rglob("000000.*")):  # frames 000001 and 000002: copies of it
        for other in ("000001", "000002"):
            shutil.copy(path, path.with_name(other + path.suffix))
    ids = sorted(p.stem for p in (dair_copy / "velodyne").glob("*.pcd"))
    assert len(ids) == 3
    (dair_copy / "split_data.json").write_text(json.dumps({"train": ids[:-1], "test": ids[-1:]}))
    os.remove(dair_copy / "label" / "virtuallidar" / f"{ids[-1]}.json")
    assert DairV2XIDataset(dair_copy, "train", lidar_only=True).frame_ids == ids[:-1]
    os.remove(dair_copy / "label" / "virtuallidar" / f"{ids[0]}.json")
    dataset = DairV2XIDataset(dair_copy, "train", lidar_only=True)
    with pytest.raises(CodInputError, match=rf"{ids[0]}\.json"):
        dataset[0]


def test_dair_split_list_naming_a_frame_that_is_not_there_is_an_error(dair_copy):
    """A listed frame without a point cloud (or data_info.json entry) is not left out silently:
    its labels would leave the evaluation without a word."""
    (dair_copy / "data_info.json").unlink(missing_ok=True)
    ids = sorted(p.stem for p in (dair_copy / "velodyne").glob("*.pcd"))
    split_json = dair_copy / "split_data.json"
    split_json.write_text(json.dumps({"train": [*ids, "999998", "999999"], "val": ids[:1]}))
    with pytest.raises(CodInputError) as exc:
        DairV2XIDataset(dair_copy, "train", lidar_only=True)
    _one_line(
        exc,
        split_json,
        f"split 'train' lists 2 of its {len(ids) + 2} frames that velodyne/ lacks "
        "('999998', '999999'); list only the frames that are there",
    )
    assert DairV2XIDataset(dair_copy, "val", lidar_only=True).frame_ids == ids[:1]
    split_json.unlink()
    listing = dair_copy / "ImageSets" / "val.txt"
    listing.parent.mkdir()
    listing.write_text("".join(f"{i}\n" for i in [*ids[:1], "1", "2", "3", "4"]))
    with pytest.raises(CodInputError) as exc:
        DairV2XIDataset(dair_copy, "val", lidar_only=True)
    _one_line(exc, listing, "lists 4 of its 5 frames that velodyne/ lacks ('1', '2', '3', ...)")


@pytest.mark.parametrize("data_info", [True, False])
@pytest.mark.parametrize("listed", [0, "0", "000000", "00"])
def test_dair_split_id_selects_the_frame_with_its_number(dair_copy, listed, data_info):
    """A whole-number id (``0``) or one without the zero padding (``"0"``) in split_data.json
    selects frame ``000000``, as the duplicate check already took it for that frame (before,
    ``0`` selected nothing: the frame was dropped, then an error named ``'0'``)."""
    if not data_info:
        (dair_copy / "data_info.json").unlink(missing_ok=True)
    (dair_copy / "split_data.json").write_text(json.dumps({"train": [listed]}))
    assert DairV2XIDataset(dair_copy, "train", lidar_only=True).frame_ids == ["000000"]


@pytest.mark.parametrize("listed,shown", [(5, "'5'"), ("7", "'7'"), ("x0", "'x0'")])
def test_dair_split_id_matching_no_frame_is_still_an_error(dair_copy, listed, shown):
    split_json = dair_copy / "split_data.json"
    split_json.write_text(json.dumps({"train": [listed, "000000"]}))
    with pytest.raises(CodInputError) as exc:
        DairV2XIDataset(dair_copy, "train", lidar_only=True)
    message = f"split 'train' lists 1 of its 2 frames that data_info.json lacks ({shown})"
    _one_line(exc, split_json, message)


def test_dair_split_id_that_is_a_boolean_is_no_frame_id(dair_copy):
    split_json = dair_copy / "split_data.json"
    split_json.write_text(json.dumps({"train": [True]}))
    with pytest.raises(CodInputError) as exc:
        DairV2XIDataset(dair_copy, "train", lidar_only=True)
    _one_line(exc, split_json, "split 'train': entry 0 is a boolean (true), not a frame id")
