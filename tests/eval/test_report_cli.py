"""Result objects, JSON/Markdown/PNG writers, the cod-eval command and the cod plugin hook."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import click
import pytest
from click.testing import CliRunner
from rich.console import Console

import cod_eval
from cod_eval import KittiEvaluator, cp_tables, evaluate_cp, evaluate_kitti, kitti_tables
from cod_eval.cli import main
from cod_eval.report import write_json, write_markdown


@pytest.fixture(scope="module")
def kitti_fixture(shared_dir: Path) -> Path:
    return shared_dir / "fixtures" / "kitti_eval"


@pytest.fixture(scope="module")
def cp_fixture(shared_dir: Path) -> Path:
    return shared_dir / "fixtures" / "cp"


def test_kitti_to_dict_has_the_documented_shape(kitti_fixture: Path, tmp_path: Path) -> None:
    result = evaluate_kitti(kitti_fixture / "label_2", kitti_fixture / "results")
    data = result.to_dict()
    assert list(data["kitti"]) == ["Car", "Pedestrian", "Cyclist"]
    for per_metric in data["kitti"].values():
        assert list(per_metric) == ["bbox", "bev", "3d", "aos"]
        for entry in per_metric.values():
            assert set(entry) == {"R11", "R40"}
            assert all(len(entry[v]) == 3 and all(0 <= x <= 100 for x in entry[v]) for v in entry)
    assert data["settings"]["overlaps"] == "strict" and data["settings"]["frames"] == 300
    assert data["settings"]["min_overlap"]["Car"]["3d"] == 0.7
    expected_map = [
        sum(data["kitti"][c]["3d"]["R40"][d] for c in data["kitti"]) / 3 for d in range(3)
    ]
    assert data["mAP"]["3d"]["R40"] == pytest.approx(expected_map)
    path = write_json(tmp_path / "k.json", result)
    assert json.loads(path.read_text()) == json.loads(json.dumps(data))
    md = write_markdown(tmp_path / "k.md", result, variant="R11").read_text()
    assert "## 3D AP (R11, strict overlaps)" in md and "| **mAP** |" in md
    assert f"| Car | {data['kitti']['Car']['3d']['R11'][0]:.2f} |" in md
    assert not list(tmp_path.glob(".*tmp"))


def test_rich_tables_render(kitti_fixture: Path, cp_fixture: Path) -> None:
    result = evaluate_kitti(kitti_fixture / "label_2", kitti_fixture / "results", metrics=["3d"])
    console = Console(record=True, width=100)
    for table in kitti_tables(result):
        console.print(table)
    text = console.export_text()
    assert "3D AP (R40, strict overlaps)" in text and "mAP" in text
    assert f"{result.ap['Car']['3d'].r40[1]:.2f}" in text
    cp = evaluate_cp(cp_fixture / "label_2", cp_fixture / "results")
    console = Console(record=True, width=120)
    for table in cp_tables(cp):
        console.print(table)
    assert "56.86" in console.export_text()


def test_evaluator_matches_folder_evaluation(kitti_fixture: Path) -> None:
    from cod_eval.kitti_dirs import load_kitti_dirs

    loaded = load_kitti_dirs(kitti_fixture / "label_2", kitti_fixture / "results")
    evaluator = KittiEvaluator(metrics=["bbox", "3d"])
    for g, d in zip(loaded.gt, loaded.dt):
        evaluator.process(g, d)
    got = evaluator.evaluate()
    ref = evaluate_kitti(
        kitti_fixture / "label_2", kitti_fixture / "results", metrics=["bbox", "3d"]
    )
    assert got.to_dict()["kitti"] == ref.to_dict()["kitti"]


def test_pr_curve_pngs(kitti_fixture: Path, tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    from cod_eval.plots import write_pr_curves

    result = evaluate_kitti(kitti_fixture / "label_2", kitti_fixture / "results", classes=["Car"])
    paths = write_pr_curves(result, tmp_path / "plots")
    assert sorted(p.name for p in paths) == [
        "car_3d.png",
        "car_aos.png",
        "car_bbox.png",
        "car_bev.png",
    ]
    assert all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in paths)


def test_cli_kitti_writes_json_and_markdown(kitti_fixture: Path, tmp_path: Path) -> None:
    out_json, out_md = tmp_path / "r" / "kitti.json", tmp_path / "kitti.md"
    runner = CliRunner()
    res = runner.invoke(
        main,
        [
            "kitti",
            str(kitti_fixture / "label_2"),
            str(kitti_fixture / "results"),
            "--classes",
            "car,pedestrian",
            "--metrics",
            "bbox",
            "--metrics",
            "3d",
            "--r11",
            "--json",
            str(out_json),
            "--markdown",
            str(out_md),
        ],
    )
    assert res.exit_code == 0, res.output
    assert "3D AP (R11, strict overlaps)" in res.output
    data = json.loads(out_json.read_text())
    assert list(data["kitti"]) == ["Car", "Pedestrian"]
    assert list(data["kitti"]["Car"]) == ["bbox", "3d"]
    expected = json.loads((kitti_fixture / "expected_official_devkit.json").read_text())
    assert data["kitti"]["Car"]["3d"]["R40"] == pytest.approx(
        expected["car_detection_3d"]["R40"], abs=0.01
    )
    assert "## 2D bbox AP (R11" in out_md.read_text()


def test_cli_cp_with_options(cp_fixture: Path, tmp_path: Path) -> None:
    out = tmp_path / "cp.json"
    res = CliRunner().invoke(
        main,
        [
            "cp",
            str(cp_fixture / "label_2"),
            str(cp_fixture / "results" / "data"),
            "--iou-3d",
            "0.7",
            "--iou-2d",
            "0.7",
            "--json",
            str(out),
        ],
    )
    assert res.exit_code == 0, res.output
    data = json.loads(out.read_text())
    ref = json.loads((cp_fixture / "expected_cp_iou07.json").read_text())
    for cls, counts in ref["cp"].items():
        assert {k: data["cp"][cls][k] for k in counts} == pytest.approx(counts)
    assert data["settings"]["iou_3d"] == 0.7 and data["settings"]["score_threshold"] is None
    md = tmp_path / "cp.md"
    res = CliRunner().invoke(
        main,
        [
            "cp",
            str(cp_fixture / "label_2"),
            str(cp_fixture / "results"),
            "--score-threshold",
            "0.5",
            "--difficulty",
            "moderate",
            "--markdown",
            str(md),
        ],
    )
    assert res.exit_code == 0, res.output
    assert md.read_text().startswith(
        "# Consistency Precision (IoU3D ≥ 0.5, IoU2D ≥ 0.5, score ≥ 0.5, difficulty moderate)"
    )


def test_cli_errors_are_one_line(tmp_path: Path) -> None:
    gt, res_dir = tmp_path / "gt", tmp_path / "res"
    gt.mkdir()
    res_dir.mkdir()
    (gt / "000000.txt").write_text("Car 0 0 0 0 0 10 50 1.5 1.6 3.9 0 1.7 20 0\n")
    (res_dir / "000000.txt").write_text("Car -1 -1 0 0 0 10 50 1.5 1.6 3.9 0 1.7 20 0 nope\n")
    res = CliRunner().invoke(main, ["kitti", str(gt), str(res_dir)])
    assert res.exit_code == 1
    assert res.output.strip().splitlines() == [
        f"Error: {res_dir / '000000.txt'}:1: column 16 (score) is not a number: 'nope'"
    ]
    res = CliRunner().invoke(main, ["kitti", str(gt), str(res_dir), "--metrics", "map"])
    assert res.exit_code == 2 and "unknown metric(s) map" in res.output
    res = CliRunner().invoke(main, ["cp", str(gt), str(res_dir), "--classes", "Bus"])
    assert res.exit_code == 2 and "unknown class 'Bus'" in res.output


def test_cli_empty_result_dir_is_an_error(tmp_path: Path) -> None:
    """No result file at all: the library warns and scores 0; the CLI exits 1, one line."""
    gt, res_dir = tmp_path / "gt", tmp_path / "res"
    gt.mkdir()
    res_dir.mkdir()
    (gt / "000000.txt").write_text("Car 0 0 0 0 0 10 50 1.5 1.6 3.9 0 1.7 20 0\n")
    res = CliRunner().invoke(
        main, ["kitti", str(gt), str(res_dir), "--json", str(tmp_path / "o.json")]
    )
    assert res.exit_code == 1
    assert res.output.count("no result files") == 1
    assert res.stderr.strip().splitlines()[-1].startswith(f"Error: {res_dir}: no result files")
    assert not (tmp_path / "o.json").exists()


def test_version_and_help() -> None:
    res = CliRunner().invoke(main, ["--version"])
    assert res.exit_code == 0 and cod_eval.__version__ in res.output
    res = CliRunner().invoke(main, ["--help"])
    assert all(cmd in res.output for cmd in ("kitti", "cp", "bench"))


def test_cod_plugin_adds_an_eval_group(kitti_fixture: Path) -> None:
    from cod_eval.cod_plugin import cod_register_commands

    @click.group()
    def cod() -> None:
        pass

    cod_register_commands(cod)
    assert isinstance(cod.commands["eval"], click.Group)
    assert sorted(cod.commands["eval"].commands) == ["cp", "kitti"]
    res = CliRunner().invoke(
        cod,
        [
            "eval",
            "kitti",
            str(kitti_fixture / "label_2"),
            str(kitti_fixture / "results"),
            "--metrics",
            "bbox",
        ],
    )
    assert res.exit_code == 0 and "2D bbox AP" in res.output


def test_no_torch_and_no_pluggy_in_a_fresh_interpreter(kitti_fixture: Path) -> None:
    script = textwrap.dedent(
        f"""
        import sys
        import cod_eval
        import cod_eval.cod_plugin
        r = cod_eval.evaluate_kitti({str(kitti_fixture / "label_2")!r}, {str(kitti_fixture / "results")!r})
        c = cod_eval.evaluate_cp({str(kitti_fixture / "label_2")!r}, {str(kitti_fixture / "results")!r})
        assert r.ap["Car"]["3d"].r40[1] > 0 and c["Car"].gt > 0
        bad = sorted(m for m in sys.modules if m.split(".")[0] in ("torch", "pluggy", "cod_core", "matplotlib"))
        print("FORBIDDEN", bad)
        """
    )
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True)
    assert "FORBIDDEN []" in out.stdout, out.stdout + out.stderr


def test_progress_bar_only_for_large_inputs_on_a_terminal() -> None:
    import io

    from cod_eval.cli import PROGRESS_MIN_FRAMES, _progress

    terminal = Console(file=io.StringIO(), force_terminal=True)
    with _progress(terminal, PROGRESS_MIN_FRAMES - 1) as update:
        assert update is None
    with _progress(Console(file=io.StringIO()), PROGRESS_MIN_FRAMES) as update:
        assert update is None  # not a terminal (a pipe, a log file)
    with _progress(terminal, PROGRESS_MIN_FRAMES) as update:
        assert callable(update)
        for i in range(1, PROGRESS_MIN_FRAMES + 1):
            update(i, PROGRESS_MIN_FRAMES)


def test_benchmark_smoke(kitti_fixture: Path) -> None:
    from cod_eval.benchmark import run_benchmark, tile_frames
    from cod_eval.kitti_dirs import load_kitti_dirs

    loaded = load_kitti_dirs(kitti_fixture / "label_2", kitti_fixture / "results")
    gt, dt = tile_frames(loaded.gt, loaded.dt, 450)
    assert [g.frame_id for g in gt[298:302]] == ["000298", "000299", "000300", "000301"]
    assert len(gt[300]) == len(loaded.gt[0]) and len(dt[449]) == len(loaded.dt[149])
    report = run_benchmark(kitti_fixture, n_frames=40, repeats=1)
    assert report["frames"] == 40 and report["from_files_s"]["median"] > 0
    assert report["peak_traced_mib"] > 0 and report["cpu_count"] >= 1
