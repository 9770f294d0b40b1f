"""``cod data show`` finds every frame of the folders with ``--split all`` and draws coordinates
that are finite but huge without NumPy warnings; ``cod data synth --split`` takes plain split
names only. Each case edits a copy of a small synthetic set."""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from cod_datasets.cli import data
from cod_datasets.kitti import KittiDataset
from cod_datasets.show import render_frame_view


def _show(root: Path, *args: str):
    return CliRunner().invoke(data, ["show", str(root), *args])


def test_show_all_finds_a_frame_no_split_list_names(kitti_copy, tmp_path):
    """The help says ``all``: every frame; before, a frame in no list was looked for in
    ``train`` only, and a root without ``train.txt`` failed with "no split 'train'"."""
    sets = kitti_copy / "ImageSets"
    (sets / "train.txt").write_text("000000\n000001\n")
    (sets / "val.txt").write_text("000002\n")
    out = tmp_path / "v.png"
    for given in ("3", "000003"):
        result = _show(kitti_copy, "--frame", given, "--out", str(out))
        assert result.exit_code == 0, result.output
        assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    (sets / "train.txt").unlink()
    for given in ("3", "1"):
        result = _show(kitti_copy, "--frame", given, "--out", str(out))
        assert result.exit_code == 0, result.output


def test_show_all_still_names_a_frame_that_is_not_there(kitti_copy, tmp_path):
    (kitti_copy / "ImageSets" / "train.txt").unlink()
    result = _show(kitti_copy, "--frame", "17", "--out", str(tmp_path / "v.png"))
    assert result.exit_code == 1, result.output
    assert result.output.strip().count("\n") == 0, result.output
    assert "no frame '17' in any split list (ImageSets/*.txt) or training/ (4 frames)" in (
        result.output
    )
    result = _show(kitti_copy, "--frame", "3", "--split", "train", "--out", str(tmp_path / "v.png"))
    assert result.exit_code == 1 and "no split 'train'" in result.output, result.output


@pytest.mark.filterwarnings("error::RuntimeWarning")
def test_show_draws_huge_finite_points_without_warnings(kitti_copy, tmp_path):
    """A point at x = 3e38 (finite float32) overflowed float32 in the bird's-eye projection:
    exit 0 with two NumPy RuntimeWarnings (overflow, invalid value in the cast)."""
    path = kitti_copy / "training" / "velodyne" / "000000.bin"
    points = np.fromfile(path, np.float32).reshape(-1, 4)
    points[0, 0], points[1, 1], points[2, :2] = 3e38, -3e38, -3e38
    points.tofile(path)
    out = tmp_path / "v.png"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        result = _show(kitti_copy, "--frame", "0", "--out", str(out))
    assert result.exit_code == 0, (result.output, result.exception)
    assert "Warning" not in result.output, result.output
    assert out.is_file()


def test_show_leaves_out_a_box_too_far_to_draw(kitti_copy, tmp_path):
    """A label 1e30 m away (finite float32) gave OpenCV a coordinate it cannot take: a
    traceback, after NumPy warnings. It is left out of the picture; the others are drawn."""
    path = kitti_copy / "training" / "label_2" / "000000.txt"
    lines = path.read_text().splitlines()
    fields = lines[0].split()
    fields[11] = "1e30"  # camera x: LiDAR y
    path.write_text("\n".join([" ".join(fields), *lines[1:]]) + "\n")
    dataset = KittiDataset(kitti_copy, "all")
    frame = dataset.prepare(dataset.load("000000"))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        picture = render_frame_view(frame)
    assert picture.shape[1] == frame.image.shape[1]
    fields[11], fields[13] = "1", "-1e30"  # camera z: LiDAR -x, the picture's near edge
    path.write_text("\n".join([" ".join(fields), *lines[1:]]) + "\n")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        result = _show(kitti_copy, "--frame", "0", "--out", str(tmp_path / "v.png"))
    assert result.exit_code == 0, (result.output, result.exception)


@pytest.mark.parametrize(
    "split,message",
    [
        ("train=1,../../escape=1", "split name '../../escape' is not a plain word"),
        ("train=1,a/b=1", "split name 'a/b' is not a plain word"),
        ("=2", "a split name is empty"),
        ("train=1, =1", "a split name is empty"),
        ("train=1,train=1", "split 'train' is given twice"),
        # one file where case is folded (macOS, Windows): TRAIN.txt is train.txt
        ("train=1,TRAIN=1", "split 'TRAIN' is given twice (as 'train')"),
        ("all=2", "split name 'all' is taken"),
    ],
)
def test_synth_split_names_are_plain_words_given_once(tmp_path, split, message):
    out = tmp_path / "set"
    result = CliRunner().invoke(
        data, ["synth", "--out", str(out), "--frames", "2", "--split", split]
    )
    assert result.exit_code == 2, result.output
    error = [line for line in result.output.splitlines() if line.startswith("Error:")]
    assert len(error) == 1 and message in error[0], result.output
    assert not out.exists() and not (tmp_path / "escape.txt").exists()
    assert sorted(p.name for p in tmp_path.rglob("*")) == []


def test_synth_split_names_with_digits_underscore_and_dash(tmp_path):
    out = tmp_path / "set"
    result = CliRunner().invoke(
        data, ["synth", "--out", str(out), "--frames", "2", "--split", "train_1=1,val-2=1"]
    )
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in (out / "ImageSets").iterdir()) == ["train_1.txt", "val-2.txt"]


def test_write_synthetic_dataset_refuses_a_split_name_that_is_no_plain_word(tmp_path):
    from cod_datasets.synthetic import write_synthetic_dataset

    with pytest.raises(ValueError, match=re.escape("split name '../x' is not a plain word")):
        write_synthetic_dataset(
            out_dir=tmp_path / "set", frames=2, seed=0, split={"../x": 1, "val": 1}
        )
    assert not (tmp_path / "x.txt").exists()

    with pytest.raises(ValueError, match="differ only in case"):
        write_synthetic_dataset(
            out_dir=tmp_path / "set", frames=2, seed=0, split={"val": 1, "VAL": 1}
        )
