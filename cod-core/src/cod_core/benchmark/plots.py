"""Precision–recall plots that compare the methods (matplotlib, from ``cod-eval[plot]``).

Per class: ``bbox_<class>.png`` (Bbox PR at moderate difficulty, noise-free and under the
``paper`` noise side by side, one curve per method) and ``3d_<class>.png`` (3D PR at
moderate difficulty, IoU Car 0.5 / Ped. Cyc. 0.25: the detector alone vs COD). The curves are the
devkit's 41-point interpolated precision. A panel whose class has no ground-truth object at
moderate difficulty (cod-eval's ``n_gt``) draws no curve (its AP is undefined, not 0) and says so.
"""

from __future__ import annotations

import io
from collections.abc import Mapping, Sequence
from pathlib import Path

from cod_core.benchmark.plan import CLASS_NAMES
from cod_core.benchmark.run_directory import atomic_write_bytes
from cod_core.benchmark.scoring import PredictionScores

STEPS = [i / 40 for i in range(41)]
MODERATE = 1


def _pyplot():
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    return plt


def _curve(scores: PredictionScores, cls: str, metric: str, overlaps: str):
    result = scores.strict if overlaps == "strict" else scores.loose
    ap = result.ap[cls][metric]
    return None if ap.curves is None else ap.curves[MODERATE]


def _draw_panel(ax, curves: Sequence[tuple[str, object]], cls: str) -> None:
    """The methods' moderate curves (``(label, curve or None)``); a note instead where the class
    has no ground-truth object (every AP there is cod-eval's 0, undefined)."""
    drawn = [(label, c) for label, c in curves if c is not None]
    if drawn and all(c.n_gt == 0 for _label, c in drawn):
        ax.text(0.5, 0.5, f"no ground-truth {cls} objects\n(moderate): AP undefined,\nno curve",
                ha="center", va="center", fontsize=9, transform=ax.transAxes)  # fmt: skip
        return
    for label, curve in drawn:
        ax.plot(STEPS, curve.precision, label=f"{label} (AP {curve.ap_r40:.1f})")
    if drawn:
        ax.legend(loc="lower left", fontsize=7)


def _save(fig, plt, path: Path) -> Path:
    buf = io.BytesIO()
    fig.tight_layout()
    fig.savefig(buf, format="png")
    plt.close(fig)
    return atomic_write_bytes(path, buf.getvalue())


def write_pr_plots(
    scores: Mapping[str, PredictionScores],
    out_dir: Path,
    *,
    bbox_methods: Sequence[tuple[str, str]],
    ap3d_methods: Sequence[tuple[str, str]],
) -> list[Path]:
    """Write the plots; ``*_methods`` are ``(prediction prefix, legend label)`` pairs. Returns the
    paths, or an empty list when matplotlib is not installed (the report says so)."""
    plt = _pyplot()
    if plt is None:
        return []
    written = []
    for cls in CLASS_NAMES:
        fig, axes = plt.subplots(1, 2, figsize=(9, 3.4), dpi=100, sharey=True)
        for ax, noise, title in zip(axes, ("none", "paper"), ("true calibration", "paper noise")):
            curves = [
                (label, _curve(scores[f"{prefix}-{noise}"], cls, "bbox", "strict"))
                for prefix, label in bbox_methods
            ]
            _draw_panel(ax, curves, cls)
            ax.set_title(f"{cls} Bbox (moderate), {title}", fontsize=10)
            ax.set_xlim(0, 1)
            ax.set_ylim(0, 1.01)
            ax.set_xlabel("Recall")
        axes[0].set_ylabel("Precision")
        written.append(_save(fig, plt, out_dir / f"bbox_{cls.lower()}.png"))
        fig, ax = plt.subplots(figsize=(4.5, 3.4), dpi=100)
        curves = [
            (label, _curve(scores[f"{prefix}-none"], cls, "3d", "loose"))
            for prefix, label in ap3d_methods
        ]
        _draw_panel(ax, curves, cls)
        ax.set_title(f"{cls} 3D (moderate, loose IoU)", fontsize=10)
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1.01)
        ax.set_xlabel("Recall")
        ax.set_ylabel("Precision")
        written.append(_save(fig, plt, out_dir / f"3d_{cls.lower()}.png"))
    return written
