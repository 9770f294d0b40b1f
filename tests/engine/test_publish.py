"""The publish of a prediction on its own (``engine/publish.py``), with hand-made folders: an
earlier result folder the new results lack is moved out too (a tester's report: a test split's
detections beside the val split's ``label_2/``, scored with rc 0), also when the publish is
finished after an interruption; a folder a failed writer created is not left behind."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from cod_core.engine.publish import (
    JOURNAL,
    STAGING_PREFIX,
    finish_interrupted_publish,
    holding,
    publish,
)
from cod_core.errors import CodInputError


def _prediction(folder: Path, *, tag: str, parts: tuple[str, ...]) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    for name in parts:
        (folder / name).mkdir()
        (folder / name / "000000.txt").write_text(f"{tag} {name}\n")
    meta = {"method": "cod", "frames": 1, "tag": tag}
    (folder / "meta.json").write_text(json.dumps(meta))


def _staging(out: Path, *, tag: str, parts: tuple[str, ...]) -> Path:
    staging = out / f"{STAGING_PREFIX}x"
    _prediction(staging, tag=tag, parts=parts)
    return staging


def _contents(out: Path) -> dict[str, str]:
    return {
        str(p.relative_to(out)): p.read_text()
        for p in sorted(out.rglob("*"))
        if p.is_file() and not p.relative_to(out).parts[0].startswith(".")
    }


def test_an_earlier_folder_the_new_results_lack_is_moved_out(tmp_path):
    out = tmp_path / "out"
    _prediction(out, tag="val", parts=("data", "image_only", "label_2"))
    staging = _staging(out, tag="test", parts=("data",))  # a split without labels, projection
    publish(staging, out)
    assert _contents(out) == {"data/000000.txt": "test data\n", "meta.json": _meta("test")}
    assert not (out / JOURNAL).exists()


def _meta(tag: str) -> str:
    return json.dumps({"method": "cod", "frames": 1, "tag": tag})


@pytest.mark.parametrize("stop_at", [1, 2, 3])
def test_a_publish_stopped_at_any_rename_is_finished_whole(
    tmp_path, monkeypatch, fail_rename, stop_at
):
    out = tmp_path / "out"
    _prediction(out, tag="val", parts=("data", "image_only", "label_2"))
    staging = _staging(out, tag="test", parts=("data", "image_only"))
    fail_rename(stop_at)
    with pytest.raises(OSError, match="disk gone"):
        publish(staging, out)
    monkeypatch.undo()
    assert (out / JOURNAL).exists()
    assert finish_interrupted_publish(out)
    assert _contents(out) == {
        "data/000000.txt": "test data\n",
        "image_only/000000.txt": "test image_only\n",
        "meta.json": _meta("test"),
    }


def test_a_writer_that_fails_before_writing_leaves_no_folder(tmp_path):
    out = tmp_path / "new" / "run"
    with pytest.raises(RuntimeError), holding([out]):
        raise RuntimeError("bad split")
    assert not out.exists()
    existing = tmp_path / "kept"
    existing.mkdir()
    with holding([existing]):
        pass
    assert existing.is_dir()  # a folder that was there stays
    busy = "another prediction is writing"
    # one folder given twice: one lock, no false "another writer"; a second holder is refused
    with holding([out, out]), pytest.raises(CodInputError, match=busy), holding([out]):
        pass
