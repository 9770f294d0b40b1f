"""``cod bench`` table printing."""

from __future__ import annotations

import pytest

from cod_core.cli.bench import print_rows


def test_print_rows_picks_columns_and_drops_empty_ones(capsys: pytest.CaptureFixture[str]) -> None:
    rows = [
        {"name": "a", "median_ms": 1.234, "error": "", "mode": "eval"},
        {"name": "b", "median_ms": 20.0, "error": "", "mode": "train"},
    ]
    print_rows("t", rows, columns=["name", "median_ms", "error"])
    out = capsys.readouterr().out
    assert "median_ms" in out and "1.2" in out and "20.0" in out
    assert "error" not in out and "mode" not in out and "train" not in out
