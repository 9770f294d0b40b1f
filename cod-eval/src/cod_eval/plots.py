"""Precision–recall PNGs (one per class and metric, easy/moderate/hard) — ``cod-eval[plot]``.

matplotlib is imported only when a plot is drawn; without it :class:`PlotUnavailableError`
says how to install the extra.
"""

from __future__ import annotations

import io
from pathlib import Path

from cod_eval.atomic import write_bytes_atomic
from cod_eval.kitti_classes import DIFFICULTIES
from cod_eval.report import METRIC_TITLES
from cod_eval.results import KittiResult

__all__ = ["PlotUnavailableError", "require_matplotlib", "write_pr_curves"]


class PlotUnavailableError(RuntimeError):
    """matplotlib is not installed."""


def _pyplot():
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as err:
        raise PlotUnavailableError(
            "precision-recall plots need matplotlib: pip install 'cod-eval[plot]'"
        ) from err
    return plt


def require_matplotlib() -> None:
    """Raise :class:`PlotUnavailableError` now (before any work) if matplotlib is missing."""
    _pyplot()


def write_pr_curves(result: KittiResult, out_dir: str | Path) -> list[Path]:
    """Write ``<class>_<metric>.png`` for every evaluated class × metric; returns the paths.

    The x axis is the devkit's 41 recall steps (0, 1/40, …, 1) and the y axis the
    interpolated precision (orientation similarity for AOS), as the devkit's plots.
    """
    plt = _pyplot()
    out_dir = Path(out_dir)
    written = []
    steps = [i / 40 for i in range(41)]
    for cls in result.classes:
        for metric in result.metrics:
            ap = result.ap[cls][metric]
            if ap.curves is None:
                continue
            fig, ax = plt.subplots(figsize=(4.5, 3.15), dpi=100)
            for name, curve in zip(DIFFICULTIES, ap.curves):
                ax.plot(
                    steps, curve.precision, label=f"{name.capitalize()} (AP R40 {curve.ap_r40:.1f})"
                )
            ax.set_xlim(0, 1)
            ax.set_ylim(0, 1.01)
            ax.set_xlabel("Recall")
            ax.set_ylabel("Orientation similarity" if metric == "aos" else "Precision")
            ax.set_title(f"{cls} — {METRIC_TITLES[metric]}")
            ax.legend(loc="lower left", fontsize=8)
            fig.tight_layout()
            buf = io.BytesIO()
            fig.savefig(buf, format="png")
            plt.close(fig)
            written.append(
                write_bytes_atomic(out_dir / f"{cls.lower()}_{metric}.png", buf.getvalue())
            )
    return written
