"""``cod bench train``'s measurement: a row per detector with positive rates."""

from __future__ import annotations

from cod_core.engine.benchmark import run_train_benchmark


def test_train_benchmark_measures_the_step_and_the_loader(synthetic_root):
    calls = []
    rows = run_train_benchmark(data_root=synthetic_root, detectors=["pointpillars"], kind="lidar",
                               steps=1, warmup=0, frames=10, progress=lambda *a: calls.append(a))  # fmt: skip
    assert [r["detector"] for r in rows] == ["pointpillars"]
    row = rows[0]
    assert row["step_fps"] > 0 and row["loader_fps"] > 0 and row["step_ms"] > 0
    assert row["ratio"] == row["loader_fps"] / row["step_fps"]
    assert row["workers"] == 2 and row["batch"] == 2
    assert calls[0][:2] == (0, 1) and calls[-1][:2] == (1, 1)
