"""``cod run --detector all``: the combined Consistency Precision table over the detectors."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any

from cod_core.benchmark.plan import recipe_line
from cod_core.benchmark.run_directory import atomic_write_json, atomic_write_text
from cod_core.benchmark.tables import TableData, combined_cp_table


def write_combined_report(
    root: Path,
    scores: Mapping[str, Mapping[str, Mapping[str, Any]]],
    reports: Mapping[str, Path],
    *,
    seeds: int = 1,
    recipes: Mapping[str, Mapping[str, Any]] | None = None,
    steps: Mapping[str, int] | None = None,
) -> tuple[TableData, tuple[Path, Path]]:
    """``root/report.md`` and ``root/report.json`` with the CP of every detector.

    ``scores``: per detector, its run's scores (with ``--seeds N``, their mean over the seeds);
    ``reports``: per detector, the ``report.json`` they come from (in ``root/<detector>/``);
    ``recipes``: per detector, its training recipe (``plan.TINY_RECIPES``), named in report.md
    when the detectors were not all trained alike; ``steps``: per detector, the optimizer steps of
    each of its models (``plan.TINY_EPOCHS`` gives one detector more), named when they differ.
    """
    table = combined_cp_table(scores)
    if seeds > 1:
        table = replace(table, title=f"{table.title} — mean over {seeds} seeds")
    lines = ["# cod run --detector all", "", table.to_markdown(), "## Per detector", ""]
    lines += [f"- {name}: `{Path(path).with_suffix('.md')}`" for name, path in reports.items()]
    if recipes and any(recipes.values()):
        lines += ["", "## Training recipes", ""]
        lines += [f"- {name}: {recipe_line(r)}" for name, r in recipes.items()]
    if steps and len(set(steps.values())) > 1:
        lines += ["", "## Training length (optimizer steps of each model)", ""]
        lines += [f"- {name}: {n} steps" for name, n in steps.items()]
    md = atomic_write_text(root / "report.md", "\n".join(lines) + "\n")
    js = atomic_write_json(
        root / "report.json",
        {
            "tables": {table.key: table.to_dict()},
            "detectors": {name: str(path) for name, path in reports.items()},
        },
    )
    return table, (md, js)
