"""The entry point registers the datasets and the ``cod data`` commands."""

from __future__ import annotations

import click
import numpy as np
from click.testing import CliRunner

from cod_core.plugins import get_dataset, list_datasets
from cod_datasets import plugin


def test_datasets_are_registered(synthetic_kitti):
    names = {spec.name for spec in list_datasets()}
    assert {"kitti", "dair-v2x-i", "synthetic"} <= names
    ds = get_dataset("kitti").build(synthetic_kitti, "val")
    assert len(ds) == 1 and ds[0].frame_id == "000003"


def test_synthetic_dataset_generates_once(tmp_path):
    build = get_dataset("synthetic").build
    ds = build(tmp_path / "s", "train", frames=2, seed=5, generate_split={"train": 2})
    stamp = (tmp_path / "s/training/velodyne/000000.bin").stat().st_mtime_ns
    again = build(
        tmp_path / "s", "train", frames=2, seed=5, generate_split={"train": 2}, fov_only=True
    )
    assert (tmp_path / "s/training/velodyne/000000.bin").stat().st_mtime_ns == stamp
    assert len(ds) == len(again) == 2 and len(again[0].points) < len(ds[0].points)


def test_synthetic_dataset_refuses_a_stale_folder(tmp_path):
    import json

    import pytest

    from cod_core.errors import CodInputError

    build = get_dataset("synthetic").build
    build(tmp_path / "s", "train", frames=1, seed=5, generate_split={"train": 1})
    meta_path = tmp_path / "s" / "synthetic_meta.json"
    meta = json.loads(meta_path.read_text())
    meta["version"] = "1"  # as written by the generator before its people and speed changes
    meta_path.write_text(json.dumps(meta))
    with pytest.raises(CodInputError, match="'version': '1'"):
        build(tmp_path / "s", "train", frames=1, seed=5, generate_split={"train": 1})


def test_png_level(tmp_path):
    import cv2
    import pytest

    from cod_datasets.synthetic import write_synthetic_dataset

    stored = write_synthetic_dataset(out_dir=tmp_path / "a", frames=1, seed=2, split={"train": 1})
    packed = write_synthetic_dataset(
        out_dir=tmp_path / "b", frames=1, seed=2, split={"train": 1}, png_level=1
    )
    png_a, png_b = (r / "training/image_2/000000.png" for r in (stored, packed))
    assert png_b.stat().st_size < 0.8 * png_a.stat().st_size
    assert (cv2.imread(str(png_a)) == cv2.imread(str(png_b))).all()  # lossless either way
    with pytest.raises(ValueError, match=r"png_level must be 0\.\.9"):
        write_synthetic_dataset(out_dir=tmp_path / "c", frames=1, seed=2, png_level=12)
    with pytest.raises(ValueError, match="KITTI format"):
        write_synthetic_dataset(
            out_dir=tmp_path / "d", format="dair-v2x-i", frames=1, seed=2, png_level=1
        )


def _cli() -> click.Group:
    group = click.Group("cod")
    plugin.cod_register_commands(group)
    return group


def test_cli_synth_show_stats(tmp_path):
    runner = CliRunner()
    out = tmp_path / "set"
    result = runner.invoke(
        _cli(),
        [
            "data",
            "synth",
            "--out",
            str(out),
            "--frames",
            "2",
            "--seed",
            "1",
            "--split",
            "train=1,val=1",
        ],
    )
    assert result.exit_code == 0, result.output
    assert "frames/s" in result.output
    assert (out / "ImageSets/val.txt").read_text() == "000001\n"
    picture = tmp_path / "view.png"
    result = runner.invoke(
        _cli(), ["data", "show", str(out), "--frame", "000001", "--out", str(picture)]
    )
    assert result.exit_code == 0, result.output
    import cv2

    image = cv2.imread(str(picture))
    assert image.shape[1] == 1242 and image.shape[0] > 375 + 300
    assert len(np.unique(image.reshape(-1, 3), axis=0)) > 1000
    result = runner.invoke(_cli(), ["data", "stats", str(out), "--split", "train"])
    assert result.exit_code == 0, result.output
    assert "easy" in result.output and "0–20 m" in result.output


def test_cli_errors_are_one_line(tmp_path):
    runner = CliRunner()
    result = runner.invoke(
        _cli(),
        ["data", "synth", "--out", str(tmp_path / "x"), "--frames", "2", "--split", "train=5"],
    )
    assert result.exit_code != 0 and "adding up to frames=2" in result.output
    result = runner.invoke(_cli(), ["data", "stats", str(tmp_path)])
    assert result.exit_code != 0 and "not a KITTI" in result.output


def test_stats_counts_every_frame_by_default_and_synth_takes_a_layout(tmp_path) -> None:
    from click.testing import CliRunner

    from cod_core.cli.main import cli

    runner = CliRunner()
    out = tmp_path / "park"
    result = runner.invoke(
        cli, ["data", "synth", "--out", str(out), "--frames", "2", "--layout", "parking"]
    )
    assert result.exit_code == 0, result.output
    assert '"layout": "parking"' in (out / "synthetic_meta.json").read_text().replace("'", '"')
    result = runner.invoke(cli, ["data", "stats", str(out)])
    assert result.exit_code == 0, result.output
    assert "2 frames" in result.output  # train and val together
    result = runner.invoke(cli, ["data", "stats", str(out), "--split", "train"])
    assert "1 frames" in result.output
