"""Presenting results: rich tables for the terminal, Markdown and JSON files (atomic writes).

Tables follow the layout of the paper's tables: one table per metric, classes as rows
(plus mAP, the mean over classes), easy / moderate / hard as columns.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from rich.table import Table

from cod_eval.atomic import write_text_atomic
from cod_eval.results import CPResult, KittiResult

__all__ = [
    "cp_markdown",
    "cp_tables",
    "kitti_markdown",
    "kitti_tables",
    "write_json",
    "write_markdown",
]

METRIC_TITLES = {"bbox": "2D bbox AP", "bev": "BEV AP", "3d": "3D AP", "aos": "AOS"}


def _fmt(value: float | None) -> str:
    return "—" if value is None else f"{value:.2f}"


def _kitti_rows(result: KittiResult, metric: str, variant: str) -> list[tuple[str, list[str]]]:
    attr = "r11" if variant.upper() == "R11" else "r40"
    rows = []
    for c in result.classes:
        values = getattr(result.ap[c][metric], attr)
        rows.append((c, [_fmt(v) for v in values] if values else ["—"] * 3))
    mean = result.mean_ap(metric, variant)
    rows.append(("mAP", [_fmt(v) for v in mean] if mean else ["—"] * 3))
    return rows


def _kitti_title(result: KittiResult, metric: str, variant: str) -> str:
    return f"{METRIC_TITLES[metric]} ({variant.upper()}, {result.overlaps} overlaps)"


def kitti_tables(result: KittiResult, *, variant: str = "R40") -> list[Table]:
    """One rich table per metric: classes (and mAP) × easy / moderate / hard."""
    tables = []
    for metric in result.metrics:
        table = Table(title=_kitti_title(result, metric, variant))
        table.add_column("Class")
        for name in ("Easy", "Moderate", "Hard"):
            table.add_column(name, justify="right")
        for i, (name, cells) in enumerate(_kitti_rows(result, metric, variant)):
            table.add_row(name, *cells, end_section=i == len(result.classes) - 1)
        tables.append(table)
    return tables


def kitti_markdown(result: KittiResult, *, variant: str = "R40") -> str:
    """Markdown: a heading, the settings line and one table per metric."""
    lines = [
        "# KITTI object evaluation",
        "",
        f"{result.n_frames} frames, {result.frames_without_results} without result file; "
        f"{result.overlaps} minimum overlaps; AP in percent.",
        "",
    ]
    for metric in result.metrics:
        lines += [
            f"## {_kitti_title(result, metric, variant)}",
            "",
            "| Class | Easy | Moderate | Hard |",
            "|---|---:|---:|---:|",
        ]
        for name, cells in _kitti_rows(result, metric, variant):
            bold = name == "mAP"
            label = f"**{name}**" if bold else name
            lines.append(f"| {label} | " + " | ".join(cells) + " |")
        lines.append("")
    for message in result.messages:
        lines.append(f"> {message}")
    return "\n".join(lines).rstrip() + "\n"


def _cp_title(result: CPResult) -> str:
    parts = [f"IoU3D ≥ {result.iou_3d:g}", f"IoU2D ≥ {result.iou_2d:g}"]
    if result.score_threshold is not None:
        parts.append(f"score ≥ {result.score_threshold:g}")
    if result.difficulty is not None:
        parts.append(f"difficulty {result.difficulty}")
    return "Consistency Precision (" + ", ".join(parts) + ")"


_CP_HEADERS = ("Class", "GT", "Results", "3D-matched", "TCD", "CP %", "TCD/results %")


def _cp_rows(result: CPResult) -> list[list[str]]:
    rows = []
    for c in result.classes:
        r = result.per_class[c]
        rows.append(
            [
                c,
                str(r.gt),
                str(r.results),
                str(r.matched_3d),
                str(r.tcd),
                f"{r.cp:.2f}",
                f"{r.consistency_rate:.2f}",
            ]
        )
    return rows


def cp_tables(result: CPResult) -> list[Table]:
    """A rich table: classes × counts, CP and the precision-form rate."""
    table = Table(title=_cp_title(result))
    for i, name in enumerate(_CP_HEADERS):
        table.add_column(name, justify="left" if i == 0 else "right")
    for row in _cp_rows(result):
        table.add_row(*row)
    return [table]


def cp_markdown(result: CPResult) -> str:
    lines = [
        f"# {_cp_title(result)}",
        "",
        f"{result.n_frames} frames, {result.frames_without_results} without result file.",
        "",
        "| " + " | ".join(_CP_HEADERS) + " |",
        "|---|" + "---:|" * (len(_CP_HEADERS) - 1),
    ]
    lines += ["| " + " | ".join(row) + " |" for row in _cp_rows(result)]
    return "\n".join(lines) + "\n"


def write_json(path: str | Path, result: KittiResult | CPResult | dict[str, Any]) -> Path:
    """Write ``result.to_dict()`` (or a dict) as indented JSON, atomically."""
    data = result if isinstance(result, dict) else result.to_dict()
    return write_text_atomic(path, json.dumps(data, indent=2, allow_nan=False) + "\n")


def write_markdown(
    path: str | Path, result: KittiResult | CPResult, *, variant: str = "R40"
) -> Path:
    """Write the Markdown report of ``result``, atomically."""
    text = (
        kitti_markdown(result, variant=variant)
        if isinstance(result, KittiResult)
        else cp_markdown(result)
    )
    return write_text_atomic(path, text)
