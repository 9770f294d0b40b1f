"""A third-party detector plugin runs under ``cod run`` by its name like a built-in one."""

from __future__ import annotations

import json

import pytest


def test_run_with_the_example_plugin_detector(micro_run, tmp_path):
    pytest.importorskip("cod_plugin_example", reason="examples/cod-plugin-example is not installed")
    out = tmp_path / "run"
    result = micro_run("--detector", "bev-cluster", "--out", str(out))
    assert result.exit_code == 0, result.output
    report = json.loads((out / "report.json").read_text())
    assert report["plan"]["settings"]["detector"] == "bev-cluster"
    meta = json.loads((out / "predict" / "cod-none" / "meta.json").read_text())
    assert meta["detector"] == "bev-cluster"
    # every table of a run but the branch-weight one (no detector is trained alone)
    assert set(report["tables"]) == {
        "ap3d_loose", "ap3d_strict", "bbox", "cp", "cp_counts", "class_confusion", "noise",
        "projection_ceiling",
    }  # fmt: skip
    assert "bev-cluster alone (projection)" in report["tables"]["ap3d_loose"]["rows"][0][0]
