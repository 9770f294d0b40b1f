"""``cod data split``: a seeded, disjoint train/val split written as ``ImageSets`` lists that the
KITTI reader then takes, and a published list never replaced by accident."""

from __future__ import annotations

import shutil

import pytest
from click.testing import CliRunner

from cod_core.errors import CodInputError
from cod_datasets.cli import data
from cod_datasets.kitti import KittiDataset
from cod_datasets.split_lists import draw_split, write_split_lists


def test_split_is_disjoint_complete_seeded_and_sized():
    ids = [f"{i:06d}" for i in range(10)]
    split = draw_split(ids, val_fraction=0.3, seed=4)
    assert len(split["val"]) == 3 and len(split["train"]) == 7
    assert not set(split["train"]) & set(split["val"])
    assert sorted(split["train"] + split["val"]) == ids
    assert draw_split(ids, val_fraction=0.3, seed=4) == split
    others = [draw_split(ids, val_fraction=0.3, seed=s)["val"] for s in range(5, 10)]
    assert any(o != split["val"] for o in others)


def test_each_split_keeps_a_frame():
    assert [len(v) for v in draw_split(["a", "b"], val_fraction=0.9, seed=0).values()] == [1, 1]
    assert [len(v) for v in draw_split(["a", "b"], val_fraction=0.01, seed=0).values()] == [1, 1]
    with pytest.raises(ValueError, match="at least 2 frames"):
        draw_split(["a"], val_fraction=0.5, seed=0)


def test_existing_list_is_not_replaced_without_overwrite(tmp_path):
    (tmp_path / "ImageSets").mkdir()
    (tmp_path / "ImageSets" / "val.txt").write_text("000001\n")
    with pytest.raises(CodInputError, match=r"val\.txt: a split list is already there"):
        write_split_lists(tmp_path, ["000000", "000001"])
    assert (tmp_path / "ImageSets" / "val.txt").read_text() == "000001\n"
    write_split_lists(tmp_path, ["000000", "000001", "000002"], overwrite=True)
    train = (tmp_path / "ImageSets" / "train.txt").read_text().split()
    val = (tmp_path / "ImageSets" / "val.txt").read_text().split()
    assert sorted(train + val) == ["000000", "000001", "000002"] and len(val) == 2


def test_cli_writes_lists_the_kitti_reader_takes(kitti_samples, tmp_path):
    root = tmp_path / "kitti"
    shutil.copytree(kitti_samples, root)
    everything = KittiDataset(root, "all", lidar_only=True).frame_ids
    assert KittiDataset(root, "val", lidar_only=True).frame_ids == everything  # no lists yet

    result = CliRunner().invoke(data, ["split", str(root), "--val-fraction", "0.5"])
    assert result.exit_code == 0, result.output
    assert "train.txt (3 frames)" in result.output and "val.txt (3 frames)" in result.output
    train = KittiDataset(root, "train", lidar_only=True).frame_ids
    val = KittiDataset(root, "val", lidar_only=True).frame_ids
    assert len(train) == len(val) == 3
    assert sorted(train + val) == everything

    again = CliRunner().invoke(data, ["split", str(root)])
    assert again.exit_code == 1
    assert again.output.strip().count("\n") == 0 and "--force replaces it" in again.output


def test_cli_refuses_a_dair_root_with_split_data_and_one_with_too_few_frames(
    synthetic_dair, tmp_path
):
    root = tmp_path / "dair"
    shutil.copytree(synthetic_dair, root)
    args = ["split", str(root), "--format", "dair-v2x-i"]
    result = CliRunner().invoke(data, args)
    assert result.exit_code == 1
    assert "split_data.json: the DAIR-V2X-I reader takes its splits from this file" in result.output
    (root / "split_data.json").unlink()
    result = CliRunner().invoke(data, args)
    assert result.exit_code == 1
    assert f"{root}: a train/val split needs at least 2 frames, got 1" in result.output
    assert not (root / "ImageSets").exists()
