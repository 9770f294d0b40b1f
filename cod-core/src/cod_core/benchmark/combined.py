"""``cod run --detector all``: the combined Consistency Precision table over the detectors."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING

from cod_core.benchmark.run_directory import atomic_write_json, atomic_write_text
from cod_core.benchmark.tables import TableData, combined_cp_table

if TYPE_CHECKING:
    from cod_core.benchmark.stages import BenchmarkRun


def write_combined_report(
    root: Path, runs: Mapping[str, BenchmarkRun]
) -> tuple[TableData, tuple[Path, Path]]:
    """``root/report.md`` and ``root/report.json`` with the CP of every detector; each detector's
    own report stays in ``root/<detector>/``."""
    scores = {name: run.load_scores() for name, run in runs.items()}
    table = combined_cp_table(scores)
    lines = ["# cod run --detector all", "", table.to_markdown(), "## Per detector", ""]
    lines += [f"- {name}: `{run.root / 'report.md'}`" for name, run in runs.items()]
    md = atomic_write_text(root / "report.md", "\n".join(lines) + "\n")
    js = atomic_write_json(
        root / "report.json",
        {
            "tables": {table.key: table.to_dict()},
            "detectors": {name: str(run.root / "report.json") for name, run in runs.items()},
        },
    )
    return table, (md, js)
