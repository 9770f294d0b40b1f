"""``cod bench cod``'s figures: COD and the separate run time the same inputs and queries."""

from __future__ import annotations

from cod_core.fusion.benchmark import run_benchmark


def test_benchmark_times_cod_against_the_separate_run_with_real_queries() -> None:
    steps = []
    (record,) = run_benchmark(
        presets=("tiny",), quick=True, progress=lambda d, t, label: steps.append((d, t))
    )
    assert steps == [(0, 1), (1, 1)]
    assert record["name"] == "cod:pointpillars tiny 384x128" and record["runs"] == 4
    assert int(record["queries"]) >= 5  # the toy frame's 5-8 objects are the queries
    assert record["cod_ms"] > 0 and record["separate_ms"] > 0
    expected = 100.0 * (record["cod_ms"] / record["separate_ms"] - 1.0)
    assert abs(record["overhead_%"] - expected) < 0.2
