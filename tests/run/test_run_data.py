"""The data stage's check of a user root: an empty split, or val frames that are also train
frames, stop the run in one line that says what to fix."""

from __future__ import annotations

import pytest

from cod_core.benchmark.run_data import check_held_out
from cod_core.errors import CodInputError


class _Split(list):
    def __init__(self, ids):
        super().__init__(ids)
        self.frame_ids = list(ids)


def test_disjoint_splits_and_unnamed_frames_pass(tmp_path):
    check_held_out(_Split(["1", "2"]), _Split(["3"]), root=tmp_path)
    check_held_out([object()], [object()], root=tmp_path)  # a plugin's frames without ids


def test_an_empty_split_is_refused(tmp_path):
    with pytest.raises(CodInputError, match="the val split holds no frames"):
        check_held_out(_Split(["1"]), _Split([]), root=tmp_path)


def test_overlapping_lists_are_named(tmp_path):
    (tmp_path / "ImageSets").mkdir()
    (tmp_path / "ImageSets" / "val.txt").write_text("2\n")
    with pytest.raises(CodInputError) as caught:
        check_held_out(_Split(["1", "2"]), _Split(["2"]), root=tmp_path)
    message = str(caught.value)
    assert message.startswith(f"{tmp_path}: the train and val splits share 1 of the 1 val frames")
    assert "make the split lists (ImageSets/val.txt) disjoint" in message
