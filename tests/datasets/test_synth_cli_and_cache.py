"""``cod data synth`` into a used folder, the synthetic cache key, and ``cod data show`` (issue 12)."""

from __future__ import annotations

import json
from pathlib import Path

import click
import numpy as np
import pytest
from click.testing import CliRunner

from cod_core.errors import CodInputError
from cod_datasets import plugin
from cod_datasets.synthetic import (
    GENERATOR_VERSION,
    generator_settings,
    synthetic_cache_key,
    write_synthetic_dataset,
)
from cod_datasets.synthetic.dataset import build_synthetic


def _cli() -> click.Group:
    group = click.Group("cod")
    plugin.cod_register_commands(group)
    return group


def _synth(out: Path, *args: str):
    return CliRunner().invoke(_cli(), ["data", "synth", "--out", str(out), *args])


# ---------------------------------------------------------------------------- cache key

_BASE = dict(format="kitti", frames=10, seed=0)


@pytest.mark.parametrize(
    "change",
    [
        {"format": "dair-v2x-i"},
        {"frames": 11},
        {"seed": 1},
        {"split": {"train": 5, "val": 5}},
        {"split": {"val": 2, "train": 8}},  # same counts, other order: other ids per split
        {"png_level": 1},
        {"layout": "parking"},
        {"cars": (2, 3)},
        {"cross_prob": 0.9},
        {"pedestrians": (0, 0)},
    ],
    ids=lambda c: ",".join(c),
)
def test_cache_key_covers_every_option(change):
    assert synthetic_cache_key(**_BASE) != synthetic_cache_key(**{**_BASE, **change})


@pytest.mark.parametrize(
    "change",
    [{"image_scale": 0.5}, {"calibration_error_deg": 1.0}, {"calibration_error_m": 0.0}],
    ids=lambda c: ",".join(c),
)
def test_cache_key_covers_the_dair_options(change):
    dair = {**_BASE, "format": "dair-v2x-i"}
    assert synthetic_cache_key(**dair) != synthetic_cache_key(**{**dair, **change})


def test_cache_key_is_equal_for_the_same_files():
    explicit = dict(split={"train": 8, "val": 2}, png_level=0, layout="street", cross_prob=0.3)
    assert synthetic_cache_key(**_BASE) == synthetic_cache_key(**_BASE, **explicit)
    assert synthetic_cache_key(**_BASE) == synthetic_cache_key(**_BASE, out_dir="x", on_frame=None)
    key = synthetic_cache_key(**_BASE)
    assert len(key) == 16 and int(key, 16) >= 0


def test_cache_key_includes_the_generator_version(monkeypatch):
    import cod_datasets.synthetic.settings as settings

    before = synthetic_cache_key(**_BASE)
    assert generator_settings(**_BASE)["version"] == GENERATOR_VERSION
    monkeypatch.setattr(settings, "GENERATOR_VERSION", GENERATOR_VERSION + ".1")
    assert synthetic_cache_key(**_BASE) != before


def test_cache_key_rejects_unknown_options():
    with pytest.raises(ValueError, match="unknown scene option"):
        synthetic_cache_key(**_BASE, colour="red")


def test_meta_records_the_cache_key(tmp_path):
    options = dict(frames=2, seed=4, split={"train": 2}, layout="parking")
    root = write_synthetic_dataset(out_dir=tmp_path / "p", **options)
    meta = json.loads((root / "synthetic_meta.json").read_text())
    assert meta["cache_key"] == synthetic_cache_key(**options)


def test_synthetic_dataset_refuses_a_set_of_another_layout(tmp_path):
    """A parking set must not be reused for a street run (the key covers the layout)."""
    root = tmp_path / "cache"
    build_synthetic(
        root,
        "train",
        frames=1,
        seed=5,
        generate_split={"train": 1},
        scene_options={"layout": "parking"},
    )
    with pytest.raises(CodInputError, match="cache_key"):
        build_synthetic(root, "train", frames=1, seed=5, generate_split={"train": 1})
    with pytest.raises(CodInputError, match="cache_key"):
        build_synthetic(
            root,
            "train",
            frames=1,
            seed=5,
            generate_split={"val": 1},
            scene_options={"layout": "parking"},
        )
    again = build_synthetic(
        root,
        "train",
        frames=1,
        seed=5,
        generate_split={"train": 1},
        scene_options={"layout": "parking"},
    )
    assert len(again) == 1


def test_synthetic_dataset_dair_defaults_to_half_resolution(tmp_path):
    ds = build_synthetic(
        tmp_path / "d", "train", frames=1, seed=1, format="dair-v2x-i", generate_split={"train": 1}
    )
    assert ds[0].image.shape == (540, 960, 3)


def test_synthetic_dataset_replaces_an_unfinished_set(tmp_path):
    from cod_datasets.synthetic.writer import UNFINISHED_MARKER

    root = tmp_path / "s"

    def stop(*_args):
        raise KeyboardInterrupt  # as Ctrl-C stops the writer before its meta file

    with pytest.raises(KeyboardInterrupt):
        write_synthetic_dataset(out_dir=root, frames=3, seed=5, split={"train": 3}, on_frame=stop)
    assert (root / UNFINISHED_MARKER).exists() and not (root / "synthetic_meta.json").exists()
    ds = build_synthetic(root, "train", frames=1, seed=5, generate_split={"train": 1})
    assert ds.frame_ids == ["000000"]
    assert sorted(p.name for p in (root / "training/velodyne").iterdir()) == ["000000.bin"]
    assert not (root / UNFINISHED_MARKER).exists()


def test_synthetic_dataset_never_writes_into_a_folder_of_other_data(tmp_path, kitti_samples):
    """A KITTI root given with the default synthetic dataset (a forgotten --dataset kitti):
    before, its frames were replaced by synthetic ones."""
    import shutil

    root = tmp_path / "kitti"
    shutil.copytree(kitti_samples, root)
    before = {p: p.read_bytes() for p in root.rglob("*") if p.is_file()}
    with pytest.raises(CodInputError, match=r"no synthetic set .*pass --dataset kitti"):
        build_synthetic(root, "train", frames=1, seed=5, generate_split={"train": 1})
    assert {p: p.read_bytes() for p in root.rglob("*") if p.is_file()} == before


# ---------------------------------------------------------------------------- cod data synth


def test_synth_refuses_a_folder_holding_another_set_and_force_replaces_it(tmp_path):
    out = tmp_path / "set"
    assert _synth(out, "--frames", "3", "--split", "train=3").exit_code == 0
    result = _synth(out, "--frames", "2", "--seed", "1")
    assert result.exit_code == 1
    assert "already holds a synthetic set" in result.output and "--force" in result.output
    assert len(result.output.strip().splitlines()) == 1, result.output
    assert (out / "training/velodyne/000002.bin").exists()  # untouched
    result = _synth(out, "--frames", "2", "--seed", "1", "--force")
    assert result.exit_code == 0, result.output
    velodyne = sorted(p.name for p in (out / "training/velodyne").iterdir())
    assert velodyne == ["000000.bin", "000001.bin"]  # the old third frame is gone
    meta = json.loads((out / "synthetic_meta.json").read_text())
    assert meta["frames"] == 2 and meta["seed"] == 1
    assert (out / "ImageSets/train.txt").read_text() == "000000\n"


def test_synth_force_never_deletes_other_files(tmp_path):
    out = tmp_path / "home"
    out.mkdir()
    (out / "thesis.tex").write_text("precious")
    result = _synth(out, "--frames", "1", "--force")
    assert result.exit_code == 1 and "not part of a dataset (thesis.tex)" in result.output
    assert (out / "thesis.tex").read_text() == "precious"
    assert sorted(p.name for p in out.iterdir()) == ["thesis.tex"]


def test_synth_help_says_how_frames_are_split():
    result = CliRunner().invoke(_cli(), ["data", "synth", "--help"])
    assert result.exit_code == 0
    text = " ".join(result.output.split())
    assert "80 % go to train and the rest to val" in text
    assert "--force" in text and "--image-scale" in text


def test_synth_into_a_path_under_a_file_is_one_line(tmp_path):
    (tmp_path / "file").write_text("x")
    result = _synth(tmp_path / "file" / "set", "--frames", "1")
    assert result.exit_code == 1
    assert "Traceback" not in result.output and len(result.output.strip().splitlines()) == 1
    assert str(tmp_path / "file") in result.output


# ---------------------------------------------------------------------------- cod data show


@pytest.fixture(scope="module")
def shown_set(tmp_path_factory) -> Path:
    return write_synthetic_dataset(
        out_dir=tmp_path_factory.mktemp("show") / "set",
        frames=4,
        seed=2,
        split={"train": 3, "val": 1},
    )


def _show(root: Path, *args: str):
    return CliRunner().invoke(_cli(), ["data", "show", str(root), *args])


@pytest.mark.parametrize("given", ["3", "03", "000003"])
def test_show_finds_a_frame_by_its_number(shown_set, tmp_path, given):
    out = tmp_path / "view.png"
    result = _show(shown_set, "--frame", given, "--out", str(out))
    assert result.exit_code == 0, result.output
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_show_unknown_frame_is_one_line(shown_set, tmp_path):
    """With the default --split all the frame is looked for in every split list; before, the
    message named split 'train' alone, as if it had been asked for."""
    result = _show(shown_set, "--frame", "17", "--out", str(tmp_path / "v.png"))
    assert result.exit_code == 1 and "no frame '17' in any split list" in result.output
    result = _show(shown_set, "--frame", "17", "--split", "val", "--out", str(tmp_path / "v.png"))
    assert result.exit_code == 1 and "no frame '17' in split 'val'" in result.output


def test_show_out_under_a_file_names_the_file(shown_set, tmp_path):
    (tmp_path / "a_file").write_text("x")
    result = _show(shown_set, "--frame", "1", "--out", str(tmp_path / "a_file" / "v.png"))
    assert result.exit_code == 1, result.output
    assert f"{tmp_path / 'a_file'} is a file, not a folder" in result.output


@pytest.mark.parametrize("name", ["view.jpg", "view.JPEG"])
def test_show_writes_jpeg_for_a_jpeg_name(shown_set, tmp_path, name):
    import cv2

    out = tmp_path / name
    result = _show(shown_set, "--frame", "1", "--out", str(out))
    assert result.exit_code == 0, result.output
    data = out.read_bytes()
    assert data[:3] == b"\xff\xd8\xff"  # JPEG start-of-image marker
    image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    assert image is not None and image.shape[1] == 1242


@pytest.mark.parametrize("name", ["view.gif", "view"])
def test_show_refuses_an_unknown_extension_before_any_work(shown_set, tmp_path, name):
    result = _show(shown_set, "--frame", "1", "--out", str(tmp_path / name))
    assert result.exit_code == 1 and "unknown picture format" in result.output
    assert not (tmp_path / name).exists()


def test_show_out_under_a_regular_file_is_one_line(shown_set, tmp_path):
    (tmp_path / "f").write_text("x")
    result = _show(shown_set, "--frame", "1", "--out", str(tmp_path / "f" / "v.png"))
    assert result.exit_code == 1, result.output
    assert "Traceback" not in result.output and len(result.output.strip().splitlines()) == 1
    assert str(tmp_path / "f") in result.output


def test_show_corrupt_png_is_one_line_without_libpng_chatter(shown_set, tmp_path, capfd):
    import shutil

    root = tmp_path / "copy"
    shutil.copytree(shown_set, root)
    png = root / "training/image_2/000001.png"
    raw = bytearray(png.read_bytes())
    at = raw.find(b"IDAT")
    raw[at + 100 : at + 400] = bytes(300)  # a broken zlib stream
    png.write_bytes(bytes(raw))
    result = _show(root, "--frame", "1", "--out", str(tmp_path / "v.png"))
    assert result.exit_code == 1 and "not a readable image" in result.output
    assert len(result.output.strip().splitlines()) == 1, result.output
    captured = capfd.readouterr()
    assert "libpng" not in captured.err, captured.err
