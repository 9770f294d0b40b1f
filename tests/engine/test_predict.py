"""``cod predict`` / ``predict``: the result layout for every method, cod-eval reading it,
meta.json, calibration noise only moving the bbox columns, and one-line bad-input errors of
``cod train`` and ``cod predict``."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from cod_core.cli.main import build_cli
from cod_core.engine import (
    ImageDetectionCache,
    MethodError,
    load_run_config,
    predict,
    predict_methods,
    train,
)
from cod_core.errors import CodInputError
from cod_eval.cli import main as cod_eval_cli

VAL_FRAMES = ("000008", "000009")


def _config(root: Path, kind: str, *overrides: str) -> dict:
    return load_run_config("tiny", overrides=[
        f"model.kind={kind}", f"data.root='{root}'", "data.options.frames=10",
        "optimization.max_steps=2", "runtime.num_workers=0", "eval.every_epochs=0", *overrides,
    ])  # fmt: skip


@pytest.fixture(scope="module")
def checkpoints(synthetic_root, tmp_path_factory) -> dict[str, Path]:
    """One short training of each kind: cod, lidar (long enough to detect cars) and image."""
    out = tmp_path_factory.mktemp("engine-checkpoints")
    found = {}
    for kind, steps in (("cod", 2), ("lidar", 40), ("image", 2)):
        config = _config(synthetic_root, kind, f"optimization.max_steps={steps}")
        result = train(config, out_dir=out / kind, progress=False)
        found[kind] = result.last_checkpoint
    return found


def _columns(folder: Path) -> list[list[str]]:
    return [
        line.split() for f in sorted(folder.glob("*.txt")) for line in f.read_text().splitlines()
    ]


def _run(*args: str) -> tuple[int, str]:
    result = CliRunner().invoke(build_cli(), list(args))
    return result.exit_code, result.output


@pytest.mark.parametrize("method", ["cod", "projection", "matching"])
def test_every_method_writes_the_layout_that_cod_eval_reads(checkpoints, tmp_path, method):
    ckpt = checkpoints["cod"] if method == "cod" else checkpoints["lidar"]
    args = ["predict", "--checkpoint", str(ckpt), "--method", method, "--out", str(tmp_path),
            "--no-progress", "--calib-noise-preset", "paper", "--seed", "3"]  # fmt: skip
    if method == "matching":
        args += ["--image-checkpoint", str(checkpoints["image"])]
    code, output = _run(*args)
    assert code == 0, output
    # the printed cod-eval command scores the model's class only (tiny: Car): its mAP is the
    # Car AP, not a third of it
    printed = " ".join(output.split())
    assert printed.endswith(f"evaluate: cod-eval kitti {tmp_path}/label_2 {tmp_path} --classes Car")
    for sub in ("data", "image_only", "label_2"):
        assert sorted(p.stem for p in (tmp_path / sub).glob("*.txt")) == list(VAL_FRAMES)
    rows = _columns(tmp_path / "data")
    assert all(len(r) == 16 for r in rows)
    assert all(r[0] == "Car" and float(r[15]) >= 0 for r in rows)
    assert all(len(r) == 15 for r in _columns(tmp_path / "label_2"))
    meta = json.loads((tmp_path / "meta.json").read_text())
    assert meta["method"] == method and meta["detector"] == "pointpillars"
    assert meta["preset"] == "tiny" and meta["seed"] == 3
    auto_device = "cuda:0" if torch.cuda.is_available() else "cpu"  # runtime.device = auto
    assert meta["device"] == auto_device
    assert meta["calibration_noise"]["rotation_std_rad"] == [0.01] * 3
    assert meta["calibration_noise"]["translation_std_m"] == [0.045] * 3
    assert meta["config"]["model"]["kind"] in ("cod", "lidar") and "cod-core" in meta["versions"]
    assert not list(tmp_path.glob(".predict-*"))  # staging removed
    for command in ("kitti", "cp"):
        result = CliRunner().invoke(
            cod_eval_cli, [command, str(tmp_path / "label_2"), str(tmp_path), "--classes", "Car"]
        )
        assert result.exit_code == 0, result.output
        assert "Car" in result.output


def test_noise_moves_the_bbox_columns_not_the_3d_ones(checkpoints, tmp_path):
    clean = predict(checkpoint=checkpoints["lidar"], out_dir=tmp_path / "clean",
                    method="projection", progress=False)  # fmt: skip
    noisy = predict(checkpoint=checkpoints["lidar"], out_dir=tmp_path / "noisy",
                    method="projection", calib_noise="rot=0.05,trans=0.2", progress=False)  # fmt: skip
    a, b = _columns(clean / "data"), _columns(noisy / "data")
    assert a and b, "the trained detector found nothing to compare"
    clean_3d = {tuple(r[8:16]): r[4:8] for r in a}
    shared = [r for r in b if tuple(r[8:16]) in clean_3d]  # some may leave the image
    # 3D columns through the TRUE calibration: rows match (only ones near the border differ)
    assert shared and len(shared) >= len(b) // 2
    moved = [np.abs(np.array(r[4:8], float) - np.array(clean_3d[tuple(r[8:16])], float)).max()
             for r in shared]  # fmt: skip
    assert max(moved) > 1.0  # bbox columns: projected through the noisy one


def test_a_frame_that_fails_to_load_is_one_line_and_leaves_no_results(
    checkpoints, synthetic_root, tmp_path
):
    root = tmp_path / "copy"
    shutil.copytree(synthetic_root, root)
    (root / "training" / "velodyne" / "000009.bin").write_bytes(b"\x00" * 10)  # not N x 4 floats
    code, output = _run("predict", "--checkpoint", str(checkpoints["lidar"]), "--method",
                        "projection", "--data-root", str(root), "--out", str(tmp_path / "out"),
                        "--no-progress")  # fmt: skip
    assert code == 1
    assert "000009" in output and "Traceback" not in output
    assert len(output.strip().splitlines()) == 1
    assert not (tmp_path / "out" / "data").exists()


def test_a_folder_that_no_prediction_wrote_is_refused_and_kept(checkpoints, synthetic_root,
                                                               tmp_path):  # fmt: skip
    """A prediction replaces ``data/``, ``image_only/`` and ``label_2/`` whole; before, ``--out``
    at a project folder deleted its ``data/``, and at a dataset root its ``label_2/``."""
    project = tmp_path / "project"
    (project / "data" / "mydataset").mkdir(parents=True)
    (project / "data" / "mydataset" / "notes.txt").write_text("mine")
    dataset = tmp_path / "dataset"
    shutil.copytree(synthetic_root / "training", dataset / "training")
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    their_meta = tmp_path / "their_meta"
    their_meta.mkdir()
    (their_meta / "meta.json").write_text('{"author": "me"}')
    for out, says in ((project, "holds data/ but no meta.json of a prediction"),
                      (dataset / "training", "holds label_2/ but no meta.json of a prediction"),
                      (a_file, "is not a folder"), (their_meta, "holds meta.json but no")):  # fmt: skip
        code, output = _run("predict", "--checkpoint", str(checkpoints["lidar"]), "--method",
                            "projection", "--out", str(out), "--no-progress")  # fmt: skip
        assert code == 1 and says in output and str(out) in output, output
        assert len(output.strip().splitlines()) == 1, output
    assert (project / "data" / "mydataset" / "notes.txt").read_text() == "mine"
    labels = sorted(p.name for p in (dataset / "training" / "label_2").iterdir())
    assert labels == sorted(p.name for p in (synthetic_root / "training" / "label_2").iterdir())
    assert (their_meta / "meta.json").read_text() == '{"author": "me"}'
    # a folder of earlier results, or of a publish cut short after its meta.json, is rewritten
    out = tmp_path / "results"
    predict(checkpoint=checkpoints["lidar"], out_dir=out, method="projection", progress=False)
    shutil.rmtree(out / "label_2")
    predict(checkpoint=checkpoints["lidar"], out_dir=out, method="projection", progress=False)
    assert sorted(p.stem for p in (out / "label_2").glob("*.txt")) == list(VAL_FRAMES)


def test_bad_inputs_are_one_line(checkpoints, synthetic_root, tmp_path):
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(checkpoints["lidar"].read_bytes()[:1000])
    text_file = tmp_path / "text.pt"
    text_file.write_text("hello\n")
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    empty_root = tmp_path / "empty"
    (empty_root / "ImageSets").mkdir(parents=True)
    (empty_root / "ImageSets" / "test.txt").write_text("000000\n")  # neither train nor val
    out = str(tmp_path / "out")
    lidar, image = str(checkpoints["lidar"]), str(checkpoints["image"])
    frames = ["--set", "data.options.frames=10"]
    cases = {
        "missing checkpoint": (["predict", "--checkpoint", str(tmp_path / "nope.pt"),
                                "--out", out], "checkpoint not found"),
        "corrupt checkpoint": (["predict", "--checkpoint", str(corrupt), "--out", out],
                               "corrupt, truncated, or no torch file): PytorchStreamReader failed "
                               "reading zip archive: failed finding central directory"),
        "text file as checkpoint": (["predict", "--checkpoint", str(text_file), "--out", out],
                                    "no torch file): KeyError '101'"),
        "image checkpoint without matching": (["predict", "--checkpoint", lidar, "--method",
                                               "projection", "--image-checkpoint", image,
                                               "--out", out], "for --method matching only"),
        "unknown method": (["predict", "--checkpoint", lidar, "--method", "fusion", "--out", out],
                           "unknown method 'fusion'"),
        "cod method on a lidar checkpoint": (["predict", "--checkpoint", lidar, "--out", out],
                                             "method cod needs a cod checkpoint"),
        "image checkpoint of another kind": (["predict", "--checkpoint", lidar, "--method",
                                              "matching", "--image-checkpoint", lidar,
                                              "--out", out],
                                             f"{lidar}: method matching needs an image (RT-DETR)"),
        "lidar method on an image checkpoint": (["predict", "--checkpoint", image, "--method",
                                                 "projection", "--out", out], "needs a 3D detector"),
        "data root without the split": (["predict", "--checkpoint", lidar, "--method",
                                         "projection", "--data-root", str(empty_root),
                                         "--dataset", "kitti", "--out", out], "no split 'val'"),
        "bad noise": (["predict", "--checkpoint", lidar, "--method", "projection",
                       "--calib-noise", "rot=much", "--out", out], "calibration noise"),
        "unknown --set key": (["train", "--data-root", str(synthetic_root), *frames, "--set",
                               "optimization.learning_rate=1", "--out", out],
                              "unknown key 'optimization.learning_rate'"),
        "unknown eval metric": (["train", "--data-root", str(synthetic_root), *frames, "--set",
                                 "eval.metric='ap/Car/3D/moderate'", "--out", out],
                                "eval.metric 'ap/Car/3D/moderate' is not computed"),
        "unknown detector": (["train", "--detector", "yolo", "--data-root", str(synthetic_root), *frames,
                              "--out", out], "unknown detector 'yolo'"),
        "train data root without the split": (["train", "--lidar-only", "--data-root",
                                               str(empty_root), "--dataset", "kitti",
                                               "--out", out], "no split 'train'"),
        "train --out at a file": (["train", "--lidar-only", "--data-root", str(synthetic_root),
                                   *frames, "--out", str(a_file)],
                                  f"{a_file}: is not a folder (a training's run folder is one)"),
    }  # fmt: skip
    if not torch.cuda.is_available():
        cases["--device cuda without a GPU"] = (
            ["predict", "--checkpoint", lidar, "--method", "projection", "--device", "cuda",
             "--out", out], "sees no CUDA GPU; use auto or cpu")  # fmt: skip
    for name, (args, message) in cases.items():
        code, output = _run(*args, "--no-progress")
        assert code == 1, f"{name}: exit {code}: {output}"
        assert message in output, f"{name}: {output}"
        assert "Traceback" not in output and len(output.strip().splitlines()) == 1, name
    assert not (tmp_path / "out" / "data").exists()


def test_resume_with_another_detector_is_one_line(synthetic_root, tmp_path):
    base = ["train", "--lidar-only", "--data-root", str(synthetic_root), "--out", str(tmp_path),
            "--max-steps", "1", "--workers", "0", "--set", "data.options.frames=10",
            "--set", "eval.every_epochs=0", "--no-progress"]  # fmt: skip
    code, output = _run(*base)
    assert code == 0, output
    code, output = _run(*base, "--detector", "second", "--resume")
    assert code == 1 and "checkpoint of another model: detector is 'pointpillars'" in output
    assert len(output.strip().splitlines()) == 1


def _files(folder: Path) -> dict[str, str]:
    """Every result file under ``folder`` (data, image_only, label_2) by relative path."""
    return {
        str(p.relative_to(folder)): p.read_text()
        for sub in ("data", "image_only", "label_2")
        for p in sorted((folder / sub).glob("*.txt"))
    }


def test_methods_sharing_a_pass_write_what_each_alone_writes(checkpoints, tmp_path):
    lidar, image = checkpoints["lidar"], checkpoints["image"]
    noise = "rot=0.02,trans=0.1"
    together = predict_methods(
        checkpoint=lidar, image_checkpoint=image, calib_noise=noise, seed=5, progress=False,
        out_dirs={"projection": tmp_path / "p", "matching": tmp_path / "m"},
    )  # fmt: skip
    assert set(together) == {"projection", "matching"}
    for method in ("projection", "matching"):
        alone = predict(
            checkpoint=lidar, image_checkpoint=image if method == "matching" else None,
            method=method, calib_noise=noise, seed=5, progress=False,
            out_dir=tmp_path / f"{method}-alone",
        )  # fmt: skip
        shared = _files(together[method])
        assert shared == _files(alone)
        assert any(text.strip() for name, text in shared.items() if name.startswith("data"))
        meta = json.loads((together[method] / "meta.json").read_text())
        assert meta["method"] == method
        assert meta["pass_shared_with"] == [{"projection": "matching"}.get(method, "projection")]
        assert (meta["image_checkpoint"] is not None) == (method == "matching")


def test_cod_and_its_3d_branch_share_a_pass(checkpoints, tmp_path):
    cod = checkpoints["cod"]
    together = predict_methods(
        checkpoint=cod, progress=False,
        out_dirs={"cod": tmp_path / "cod", "projection": tmp_path / "cod3d"},
    )  # fmt: skip
    for method, name in (("cod", "cod"), ("projection", "cod3d")):
        alone = predict(checkpoint=cod, method=method, progress=False,
                        out_dir=tmp_path / f"{name}-alone")  # fmt: skip
        assert _files(together[method]) == _files(alone)
        assert _files(alone)  # the frames were written


def test_image_detections_are_shared_across_noise_settings(checkpoints, tmp_path):
    cache = ImageDetectionCache()
    lidar, image = checkpoints["lidar"], checkpoints["image"]
    for noise in (None, "paper"):
        shared = predict_methods(
            checkpoint=lidar, image_checkpoint=image, calib_noise=noise, progress=False,
            out_dirs={"matching": tmp_path / f"shared-{noise}"}, image_cache=cache,
        )["matching"]  # fmt: skip
        alone = predict(checkpoint=lidar, image_checkpoint=image, method="matching",
                        calib_noise=noise, progress=False, out_dir=tmp_path / f"alone-{noise}")  # fmt: skip
        assert _files(shared) == _files(alone)
    batches = -(-len(VAL_FRAMES) // 2)  # the tiny preset's batch size is 2
    assert cache.hits == batches  # the second setting ran no image forward


def test_cod_and_matching_cannot_share_a_pass(checkpoints, tmp_path):
    with pytest.raises(MethodError, match="different input sizes"):
        predict_methods(
            checkpoint=checkpoints["cod"], image_checkpoint=checkpoints["image"], progress=False,
            out_dirs={"cod": tmp_path / "c", "matching": tmp_path / "m"},
        )  # fmt: skip


def test_a_first_publish_cut_short_leaves_a_folder_the_next_prediction_takes(
    checkpoints, tmp_path, monkeypatch, fail_rename
):
    """Into a folder without results meta.json moves first: a publish that stops before its
    folders moved leaves meta.json, so the folder is recognized as a prediction's (before,
    data/ without meta.json would be refused as the user's)."""
    out = tmp_path / "fresh"
    fail_rename(2)  # data/ moved, label_2/ not yet
    with pytest.raises(OSError, match="disk gone"):
        predict(checkpoint=checkpoints["lidar"], out_dir=out, method="projection", progress=False)
    monkeypatch.undo()
    assert (out / "meta.json").is_file() and (out / "data").is_dir()
    assert not (out / "label_2").exists()
    predict(checkpoint=checkpoints["lidar"], out_dir=out, method="projection", progress=False)
    assert sorted(p.stem for p in (out / "label_2").glob("*.txt")) == list(VAL_FRAMES)


def test_a_publish_cut_short_over_earlier_results_is_finished_whole(
    checkpoints, tmp_path, monkeypatch, fail_rename
):
    """Over earlier results, a publish stopped between its renames (new data/, old label_2/
    and meta.json) leaves its journal and staging folder; finishing it gives the new results
    whole, and the next prediction into the folder finishes it first."""
    from cod_core.engine.publish import JOURNAL, finish_interrupted_publish

    lidar, noise = checkpoints["lidar"], "rot=0.05,trans=0.2"
    reference = predict(checkpoint=lidar, out_dir=tmp_path / "ref", method="projection",
                        calib_noise=noise, progress=False)  # fmt: skip
    out = predict(checkpoint=lidar, out_dir=tmp_path / "out", method="projection", progress=False)
    fail_rename(3)  # data/ swapped, label_2/ not yet
    with pytest.raises(OSError, match="disk gone"):
        predict(checkpoint=lidar, out_dir=out, method="projection", calib_noise=noise,
                progress=False)  # fmt: skip
    monkeypatch.undo()
    assert (out / JOURNAL).is_file()
    assert json.loads((out / "meta.json").read_text())["calibration_noise"] is None  # old meta
    # cod-eval refuses to pair new results with old labels, however the folders are named
    for labels, results in ((out / "label_2", out), (out / "label_2", out / "data"),
                            (out / "label_2", out / "image_only"), (out / "label_2", reference),
                            (reference / "label_2", out / "data" / ".")):  # fmt: skip
        scored = CliRunner().invoke(cod_eval_cli, ["kitti", str(labels), str(results)])
        assert scored.exit_code == 1 and f"{out}: a prediction stopped while" in scored.output
    assert finish_interrupted_publish(out) and not (out / JOURNAL).exists()
    published = _files(out)
    assert any(k.startswith("data/") for k in published) and published == _files(reference)
    meta = json.loads((out / "meta.json").read_text())
    assert (
        meta["calibration_noise"]
        == json.loads((reference / "meta.json").read_text())["calibration_noise"]
    )
    assert not finish_interrupted_publish(out)  # nothing left to finish
    # the same cut, then the next prediction: it finishes the publish and replaces it
    fail_rename(3)
    with pytest.raises(OSError, match="disk gone"):
        predict(checkpoint=lidar, out_dir=out, method="projection", progress=False)
    monkeypatch.undo()
    predict(checkpoint=lidar, out_dir=out, method="projection", progress=False)
    assert not (out / JOURNAL).exists() and not list(out.glob(".predict-*"))
    assert json.loads((out / "meta.json").read_text())["calibration_noise"] is None


def test_a_second_prediction_into_a_folder_being_written_fails_at_once(checkpoints, tmp_path):
    """It would delete the first one's staging folder as stale, and the first would publish
    part of its frames with rc 0 (a tester's report)."""
    from cod_core.engine.publish import holding

    out = tmp_path / "busy"
    with holding([out]):  # as a running prediction holds it
        with pytest.raises(CodInputError, match="another prediction is writing into this folder"):
            predict(checkpoint=checkpoints["lidar"], out_dir=out, method="projection",
                    progress=False)  # fmt: skip
        code, output = _run("predict", "--checkpoint", str(checkpoints["lidar"]), "--out",
                            str(out), "--method", "projection", "--no-progress")  # fmt: skip
        assert code == 1 and output.strip().count("\n") == 0, output
    predict(checkpoint=checkpoints["lidar"], out_dir=out, method="projection", progress=False)
    assert sorted(p.stem for p in (out / "data").glob("*.txt")) == list(VAL_FRAMES)


def test_ctrl_c_while_results_move_in_says_the_next_prediction_finishes(
    checkpoints, tmp_path, monkeypatch
):
    import cod_core.engine
    from cod_core.engine.publish import JOURNAL

    out = tmp_path / "out"

    def interrupted(**kwargs):
        out.mkdir()
        (out / JOURNAL).write_text("{}")
        raise KeyboardInterrupt

    monkeypatch.setattr(cod_core.engine, "predict", interrupted)
    code, output = _run("predict", "--checkpoint", str(checkpoints["lidar"]), "--out", str(out))
    assert code == 130
    assert "the next cod predict into it finishes that move first" in " ".join(output.split())


def test_meta_json_records_an_absolute_data_root(
    checkpoints, synthetic_root, tmp_path, monkeypatch
):
    monkeypatch.chdir(synthetic_root.parent)
    out = predict(checkpoint=checkpoints["lidar"], out_dir=tmp_path / "rel", method="projection",
                  data_root=synthetic_root.name, progress=False)  # fmt: skip
    assert json.loads((out / "meta.json").read_text())["data_root"] == str(synthetic_root)
