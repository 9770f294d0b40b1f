"""The predict stage predicts the frames of the run's own data stage (the root that evaluate
scores against), not the data root a checkpoint's config remembers from its training."""

from __future__ import annotations

import json
import shutil


def test_predictions_read_the_data_stage_root_not_the_checkpoints(
    micro_run, run_to_training, tmp_path
):
    out = tmp_path / "run"
    first = run_to_training("--detector", "pointpillars", "--shared-image-head", "--out", str(out))
    assert first.exit_code == 130, first.output

    # the frames move after training: the data stage's marker names the new root, the
    # checkpoints' configs still the old one (which no longer exists)
    marker_path = out / "stages" / "data.json"
    marker = json.loads(marker_path.read_text())
    old_root = marker["outputs"]["root"]
    new_root = tmp_path / "moved-data"
    shutil.move(old_root, new_root)
    marker["outputs"]["root"] = str(new_root)
    marker_path.write_text(json.dumps(marker))

    second = micro_run("--detector", "pointpillars", "--shared-image-head", "--out", str(out))
    assert second.exit_code == 0, second.output
    metas = sorted((out / "predict").glob("*/meta.json"))
    assert len(metas) == 13, metas  # every prediction, the shared-head matching ones included
    roots = {json.loads(m.read_text())["data_root"] for m in metas}
    assert roots == {str(new_root)}
    assert (out / "report.json").is_file()
