"""``cod bench``: table printing, the detector benchmark's plan (``--quick`` = tiny presets),
medians of repeated runs, progress and the load-average line; the RT-DETR benchmark's plan."""

from __future__ import annotations

import time

import pytest
import torch
from click.testing import CliRunner

from cod_core.cli.bench import machine_line, print_rows
from cod_core.cli.main import build_cli
from cod_core.plugins import DetectorSpec


def test_print_rows_picks_columns_and_drops_empty_ones(capsys: pytest.CaptureFixture[str]) -> None:
    rows = [
        {"name": "a", "median_ms": 1.234, "error": "", "mode": "eval"},
        {"name": "b", "median_ms": 20.0, "error": "", "mode": "train"},
    ]
    print_rows("t", rows, columns=["name", "median_ms", "error"])
    out = capsys.readouterr().out
    assert "median_ms" in out and "1.2" in out and "20.0" in out
    assert "error" not in out and "mode" not in out and "train" not in out


def test_quick_detector_plan_holds_only_the_tiny_presets() -> None:
    from cod_detectors.benchmark import benchmark_plan

    quick = benchmark_plan(quick=True)
    assert {preset for _, preset in quick} == {"tiny"}
    assert {"pointpillars", "second", "pillarnet", "centerpoint"} <= {s.name for s, _ in quick}
    full = {(spec.name, preset) for spec, preset in benchmark_plan(quick=False)}
    assert ("pointpillars", "kitti") in full and ("pointpillars", "tiny") in full


class _TimedProbe(torch.nn.Module):
    """A "detector" whose n-th forward sleeps ``SLEEPS[n]`` seconds (the first is the warm-up)."""

    SLEEPS = (0.0, 0.060, 0.001, 0.025)

    def __init__(self) -> None:
        super().__init__()
        self.weight = torch.nn.Parameter(torch.zeros(7))
        self.calls = 0

    def forward(self, batch):
        time.sleep(self.SLEEPS[self.calls])
        self.calls += 1
        return []


def test_detector_benchmark_reports_the_median_of_repeated_runs(cod_plugin) -> None:
    from cod_detectors.benchmark import run_benchmark

    built: list[_TimedProbe] = []

    def build(preset, class_names, **overrides):
        built.append(_TimedProbe())
        return built[-1]

    class Probe:
        @staticmethod
        def cod_register_detectors(register):
            spec = DetectorSpec(
                name="bench-probe", description="", presets={"tiny": {}}, build=build
            )
            register(spec)

    cod_plugin(Probe, name="bench-probe")
    progress: list[tuple[int, int, str]] = []
    rows = run_benchmark(
        quick=True, detectors=("bench-probe",), progress=lambda *a: progress.append(a)
    )
    assert built[0].calls == 4  # one warm-up and 3 timed runs
    (row,) = rows
    assert row["runs"] == 3 and row["parameters"] == 7 and row["error"] == ""
    assert 25.0 <= row["forward_ms"] < 60.0  # the median (25 ms), not the min (1) or mean (29)
    assert progress == [(0, 1, "bench-probe tiny"), (1, 1, "done")]


def test_bench_detectors_cli_shows_progress_and_the_load_average(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import cod_detectors.benchmark as detector_benchmark

    def fake_run(*, quick, progress):
        assert quick
        for done, label in enumerate(("a tiny", "b tiny")):
            progress(done, 2, label)
        progress(2, 2, "done")
        row = {"detector": "a", "preset": "tiny", "cloud": "synthetic (5 points)", "runs": 3}
        return [{**row, "forward_ms": 12.5, "voxelize_ms": "", "parameters": 1, "error": ""}]

    monkeypatch.setattr(detector_benchmark, "run_benchmark", fake_run)
    result = CliRunner().invoke(build_cli(), ["bench", "detectors", "--quick"])
    assert result.exit_code == 0, result.output
    assert "[1/2] a tiny" in result.stderr and "[2/2] b tiny" in result.stderr
    assert "load average" in result.stdout and "before" in result.stdout
    assert "12.5" in result.stdout and "synthetic (5 points)" in result.stdout


@pytest.mark.parametrize("quick", [True, False])
def test_rtdetr_benchmark_plan_and_progress(monkeypatch: pytest.MonkeyPatch, quick: bool) -> None:
    import cod_core.rtdetr.benchmark as rtdetr_benchmark

    calls: list[tuple] = []
    monkeypatch.setattr(
        rtdetr_benchmark,
        "_latency",
        lambda variant, h, w, *, fused, warmup, runs: calls.append((w, h, fused, runs)) or {},
    )
    monkeypatch.setattr(
        rtdetr_benchmark, "_train_step", lambda *, batch, warmup, runs: calls.append(runs) or {}
    )
    progress: list[tuple[int, int, str]] = []
    records = rtdetr_benchmark.run_benchmark(quick=quick, progress=lambda *a: progress.append(a))
    runs = 3 if quick else 7
    fused = (False,) if quick else (False, True)
    expected = [(w, h, f, runs) for w, h in ((640, 192), (640, 640)) for f in fused] + [runs]
    assert calls == expected and len(records) == len(expected)
    assert [p[0] for p in progress] == list(range(len(expected) + 1))
    assert progress[-1] == (len(expected), len(expected), "done")
    assert progress[0][2] == "r18 640x192"


def test_machine_line_states_load_and_threads() -> None:
    line = machine_line((1.0, 2.0, 3.0), (4.5, 5.0, 6.0))
    assert line.startswith("load average 1.00 2.00 3.00 before, 4.50 5.00 6.00 after;")
    assert f"torch threads {torch.get_num_threads()}" in line


def test_bench_rtdetr_cli_shows_progress_and_the_load_average(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import cod_core.rtdetr.benchmark as rtdetr_benchmark

    def fake_run(*, quick, progress):
        assert quick
        progress(0, 1, "r18 640x192")
        progress(1, 1, "done")
        return [{"name": "r18 inference 640x192", "batch": 1, "median_ms": 41.5, "min_ms": 40.0}]

    monkeypatch.setattr(rtdetr_benchmark, "run_benchmark", fake_run)
    result = CliRunner().invoke(build_cli(), ["bench", "rtdetr", "--quick"])
    assert result.exit_code == 0, result.output
    assert "[1/1] r18 640x192" in result.stderr
    assert "41.5" in result.stdout and "load average" in result.stdout


def test_bench_train_is_listed_and_loads_only_when_asked() -> None:
    import subprocess
    import sys

    result = CliRunner().invoke(build_cli(), ["bench", "--help"])
    assert result.exit_code == 0 and "train" in result.output, result.output
    result = CliRunner().invoke(build_cli(), ["bench", "train", "--help"])
    assert result.exit_code == 0 and "--kind" in result.output, result.output
    # building the command tree must not import torch (the engine loads on demand)
    probe = "import sys, cod_core.cli.main; sys.exit(3 if 'torch' in sys.modules else 0)"
    assert subprocess.run([sys.executable, "-c", probe]).returncode == 0
