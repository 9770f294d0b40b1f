"""The paper's tables from the scores of a run: rich tables for the terminal, Markdown for report.md.

- 3D and 2D accuracy (paper Tables I/II): 3D AP and Bbox AP, easy/moderate/hard, per class and mAP;
- Consistency Precision (paper Table V): matching vs COD, per noise setting and class, the counts
  behind it, and the class each object's best 3D detection carries (the class confusion);
- noise robustness (paper Tables III/IV): Bbox AP (moderate) under each calibration noise.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from rich.table import Table

from cod_core.benchmark.plan import CLASS_NAMES, NOISE_SETTINGS, NOISE_TITLES, RunPlan
from cod_core.benchmark.table_cells import (
    class_ap,
    class_cp,
    empty_difficulties,
    fmt,
    no_truth_note,
    without_ground_truth,
)
from cod_eval.class_confusion import MISSED, OTHER

DIFFICULTIES = ("easy", "moderate", "hard")
SHORT_DIFFICULTY = {"easy": "E", "moderate": "M", "hard": "H"}
SHORT_CLASS = {"Car": "Car", "Pedestrian": "Ped.", "Cyclist": "Cyc.", "mAP": "mAP"}


@dataclass(frozen=True, kw_only=True)
class TableData:
    """A table as plain strings: ``columns`` headers, ``rows`` cells, ``caption`` a note."""

    key: str
    title: str
    columns: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    caption: str = ""

    def to_rich(self) -> Table:
        table = Table(title=self.title, caption=self.caption or None, title_justify="left")
        for i, column in enumerate(self.columns):
            table.add_column(column, justify="left" if i == 0 else "right", no_wrap=i == 0)
        for row in self.rows:
            table.add_row(*row)
        return table

    def to_markdown(self) -> str:
        lines = [f"**{self.title}**", "", "| " + " | ".join(self.columns) + " |"]
        lines.append("|" + "|".join(["---"] + ["---:"] * (len(self.columns) - 1)) + "|")
        lines += ["| " + " | ".join(row) + " |" for row in self.rows]
        if self.caption:
            lines += ["", self.caption]
        return "\n".join(lines) + "\n"

    @classmethod
    def from_dict(cls, key: str, data: Mapping[str, Any]) -> TableData:
        """The inverse of :meth:`to_dict`."""
        return cls(
            key=key,
            title=str(data["title"]),
            columns=tuple(data["columns"]),
            rows=tuple(tuple(r) for r in data["rows"]),
            caption=str(data.get("caption", "")),
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "title": self.title,
            "columns": list(self.columns),
            "rows": [list(r) for r in self.rows],
            "caption": self.caption,
        }


def _mean(values: Sequence[float | None]) -> float | None:
    shown = [v for v in values if v is not None]
    return sum(shown) / len(shown) if shown else None


def _accuracy_table(
    key: str,
    title: str,
    rows: Sequence[tuple[str, Mapping[str, Any]]],
    metric: str,
    overlaps: str,
    caption: str,
) -> TableData:
    groups = (*CLASS_NAMES, "mAP")
    columns = ["method"] + [
        f"{SHORT_CLASS[g]} {SHORT_DIFFICULTY[d]}" for g in groups for d in DIFFICULTIES
    ]
    body = []
    for label, scores in rows:
        body.append(
            (
                label,
                *(
                    fmt(class_ap(scores, g, metric, d, overlaps=overlaps))
                    for g in groups
                    for d in DIFFICULTIES
                ),
            )
        )
    shown = [scores for _label, scores in rows]
    caption += no_truth_note(
        without_ground_truth(shown), cells=empty_difficulties(shown, DIFFICULTIES)
    )
    return TableData(
        key=key, title=title, columns=tuple(columns), rows=tuple(body), caption=caption
    )


def accuracy_tables(plan: RunPlan, scores: Mapping[str, Mapping[str, Any]]) -> list[TableData]:
    """3D AP (loose: Car 0.5, Ped./Cyc. 0.25; and strict: 0.7 / 0.5) and Bbox AP (0.7 / 0.5), noise-free."""
    det = plan.settings.detector
    rows3d = [(f"{det} alone (projection)", scores["projection-none"])]
    rows2d = [
        (f"{det} + projection", scores["projection-none"]),
        (f"{det} + RT-DETR matching", scores["matching-none"]),
    ]
    if plan.settings.ablation:
        rows3d.append(("COD, trained without noise", scores["cod_clean-none"]))
        rows2d.append(("COD, trained without noise", scores["cod_clean-none"]))
    rows3d.append(("COD", scores["cod-none"]))
    if "cod3d-none" in scores:
        rows3d.append(("COD's 3D branch, raw detections", scores["cod3d-none"]))
    rows2d.append(("COD", scores["cod-none"]))
    r40 = "R40, percent, held-out validation frames, the dataset's calibration (no added noise)"
    return [
        _accuracy_table(
            "ap3d_loose",
            "3D AP (paper Table I) — IoU Car 0.5, Ped./Cyc. 0.25",
            rows3d,
            "3d",
            "loose",
            r40,
        ),
        _accuracy_table(
            "ap3d_strict",
            "3D AP — IoU Car 0.7, Ped./Cyc. 0.5 (KITTI strict)",
            rows3d,
            "3d",
            "strict",
            r40,
        ),
        _accuracy_table(
            "bbox",
            "Bbox AP (paper Table II) — IoU Car 0.7, Ped./Cyc. 0.5",
            rows2d,
            "bbox",
            "strict",
            r40,
        ),
    ]


def cp_methods(plan: RunPlan) -> list[tuple[str, str]]:
    """``(prediction prefix, row label)`` of the methods that give consistent detections."""
    methods = [("matching", "matching")]
    if plan.settings.ablation:
        methods.append(("cod_clean", "COD, trained without noise"))
    methods.append(("cod", "COD"))
    return methods


def cp_table(plan: RunPlan, scores: Mapping[str, Mapping[str, Any]]) -> TableData:
    """CP per class (3D IoU 0.5, 2D IoU 0.5): matching vs COD under every noise setting."""
    columns = ("calibration", "method", *(SHORT_CLASS[c] for c in CLASS_NAMES), "mean")
    body = []
    shown = []
    for noise in NOISE_SETTINGS:
        for prefix, label in cp_methods(plan):
            s = scores[f"{prefix}-{noise}"]
            shown.append(s)
            values = [class_cp(s, c) for c in CLASS_NAMES]
            body.append((NOISE_TITLES[noise], label, *(fmt(v) for v in values), fmt(_mean(values))))
    return TableData(
        key="cp",
        title="Consistency Precision (paper Table V) — 3D IoU 0.5, 2D IoU 0.5",
        columns=columns,
        rows=tuple(body),
        caption="percent of ground-truth objects found with a consistent 3D and 2D box"
        + no_truth_note(without_ground_truth(shown), "mean"),
    )


def _count(value: float) -> str:
    """An object count; a mean over seeds (``cod run --seeds N``) keeps one decimal."""
    return str(int(value)) if float(value).is_integer() else f"{value:.1f}"


def cp_counts_table(plan: RunPlan, scores: Mapping[str, Mapping[str, Any]]) -> TableData:
    """The counts behind CP, noise-free and under paper noise: consistent detections (TCD),
    3D matches and ground-truth objects per class — whether a method loses an object in its 3D
    box (3D matches) or in its 2D box (TCD below the 3D matches)."""
    columns = ("calibration", "method", *(SHORT_CLASS[c] for c in CLASS_NAMES))
    body = []
    for noise in ("none", "paper"):
        for prefix, label in cp_methods(plan):
            counts = scores[f"{prefix}-{noise}"]["cp"]["cp"]
            cells = [
                "/".join(_count(counts[c][k]) for k in ("tcd", "matched_3d", "gt"))
                for c in CLASS_NAMES
            ]
            body.append((NOISE_TITLES[noise], label, *cells))
    return TableData(
        key="cp_counts",
        title="CP counts — consistent / 3D-matched / ground-truth objects",
        columns=columns,
        rows=tuple(body),
        caption="TCD / Hungarian 3D matches (3D IoU 0.5) / objects; CP = TCD / objects",
    )


def confusion_table(plan: RunPlan, scores: Mapping[str, Mapping[str, Any]]) -> TableData | None:
    """Noise-free, for the 3D boxes of the detector alone and of COD: per ground-truth class,
    the objects found under their own class, under another class, or missed
    (:func:`cod_eval.class_confusion`); None for scores evaluated before it existed."""
    rows = [("projection-none", f"{plan.settings.detector} alone")]
    if plan.settings.ablation:
        rows.append(("cod_clean-none", "COD, trained without noise"))
    rows.append(("cod-none", "COD"))
    if any("class_confusion" not in scores[name] for name, _ in rows):
        return None
    columns = ("method", "object", *(f"as {SHORT_CLASS[c]}" for c in CLASS_NAMES),
               "as other", "missed", "objects")  # fmt: skip
    body = []
    for name, label in rows:
        counts = scores[name]["class_confusion"]["counts"]
        for c in CLASS_NAMES:
            row = counts[c]
            keys = (*CLASS_NAMES, OTHER, MISSED, "objects")
            body.append((label, SHORT_CLASS[c], *(_count(row[k]) for k in keys)))
    iou = scores[rows[0][0]]["class_confusion"]["iou_3d"]
    return TableData(
        key="class_confusion",
        title="Class confusion — the class each object is found under in 3D, or missed",
        columns=columns,
        rows=tuple(body),
        caption=f"noise-free; an object counts under its own class when a detection of its "
        f"class reaches 3D IoU {iou:g}, else under the class of the best other detection "
        "reaching it (found but mislabelled: missed by its class's AP and CP), else missed",
    )


def noise_table(plan: RunPlan, scores: Mapping[str, Mapping[str, Any]]) -> TableData:
    """Bbox AP (moderate) under every noise setting: projection, COD without / with noise training."""
    columns = ("calibration", "method", *(SHORT_CLASS[c] for c in (*CLASS_NAMES, "mAP")))
    methods = [("projection", "projection"), ("matching", "matching")]
    if plan.settings.ablation:
        methods.append(("cod_clean", "COD, trained without noise"))
    methods.append(("cod", "COD, trained with noise"))
    body = []
    shown = []
    for noise in NOISE_SETTINGS:
        for prefix, label in methods:
            s = scores[f"{prefix}-{noise}"]
            shown.append(s)
            body.append(
                (
                    NOISE_TITLES[noise],
                    label,
                    *(fmt(class_ap(s, c, "bbox")) for c in (*CLASS_NAMES, "mAP")),
                )
            )
    caption = "Bbox AP R40, moderate, IoU Car 0.7 / Ped. Cyc. 0.5"
    caption += no_truth_note(
        without_ground_truth(shown), cells=empty_difficulties(shown, ("moderate",))
    )
    if not plan.settings.ablation:
        caption += "; run with --ablation to add COD trained without noise"
    return TableData(
        key="noise",
        title="Bbox AP under calibration noise (paper Tables III/IV)",
        columns=columns,
        rows=tuple(body),
        caption=caption,
    )


def ceiling_table(ceilings: Mapping[str, Mapping[str, Mapping[str, Any]]]) -> TableData:
    """Projection with a perfect 3D detector (:mod:`cod_core.benchmark.ceiling`): per
    calibration, the share of moderate objects whose projected ground-truth box reaches the
    Bbox AP overlap — a ceiling on the projection baseline's recall."""
    titles = {**NOISE_TITLES, "exact": "exact extrinsic (as rendered)"}
    body = []
    for noise, classes in ceilings.items():
        cells = []
        for c in CLASS_NAMES:
            row = classes.get(c) or {}
            cells.append(
                "n/a" if row.get("share") is None else f"{row['share']:.1f} ({row['mean_iou']:.2f})"
            )
        body.append((titles.get(noise, noise), *cells))
    return TableData(
        key="projection_ceiling",
        title="Projection ceiling: ground-truth 3D boxes projected through the calibration",
        columns=("calibration", *(SHORT_CLASS[c] for c in CLASS_NAMES)),
        rows=tuple(body),
        caption="% of moderate objects whose projected box reaches IoU Car 0.7 / Ped. Cyc. 0.5 "
        "with the labelled box (mean IoU); no detector involved",
    )


def run_tables(
    plan: RunPlan,
    scores: Mapping[str, Mapping[str, Any]],
    *,
    ceilings: Mapping[str, Mapping[str, Mapping[str, Any]]] | None = None,
) -> list[TableData]:
    """Every table of one run, in report order (the projection ceiling when measured)."""
    tables = [
        *accuracy_tables(plan, scores),
        cp_table(plan, scores),
        cp_counts_table(plan, scores),
        confusion_table(plan, scores),
        noise_table(plan, scores),
    ]
    tables = [t for t in tables if t is not None]
    if ceilings:
        tables.append(ceiling_table(ceilings))
    return tables


def combined_cp_table(per_detector: Mapping[str, Mapping[str, Mapping[str, Any]]]) -> TableData:
    """Paper Table V over detectors: CP of matching and COD, noise-free and under paper noise."""
    columns = ["detector", "method"] + [
        f"{SHORT_CLASS[c]} {tag}" for tag in ("clean", "noisy") for c in CLASS_NAMES
    ]
    body = []
    for detector, scores in per_detector.items():
        for prefix, label in (("matching", "matching"), ("cod", "COD")):
            cells = [
                fmt(class_cp(scores[f"{prefix}-{noise}"], c))
                for noise in ("none", "paper")
                for c in CLASS_NAMES
            ]
            body.append((detector, label, *cells))
    missing = without_ground_truth(
        [scores[f"{p}-{n}"] for scores in per_detector.values() for p in ("matching", "cod")
         for n in ("none", "paper")]
    )  # fmt: skip
    return TableData(
        key="cp_all",
        title="Consistency Precision of every detector (paper Table V)",
        columns=tuple(columns),
        rows=tuple(body),
        caption="clean: true calibration; noisy: paper noise. 3D IoU 0.5, 2D IoU 0.5"
        + no_truth_note(missing, None),
    )
