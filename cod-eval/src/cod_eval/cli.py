"""The ``cod-eval`` command: ``kitti`` (AP), ``cp`` (Consistency Precision), ``bench``.

The same ``kitti`` and ``cp`` commands appear as ``cod eval kitti|cp`` when cod-core is
installed (see :mod:`cod_eval.cod_plugin`).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import click
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

from cod_eval import __version__
from cod_eval.cli_checks import (
    check_targets,
    clean_errors,
    finite_threshold,
    print_messages,
    write_reports,
)
from cod_eval.kitti_classes import DEFAULT_CLASSES, DIFFICULTIES, METRICS, normalize_classes
from cod_eval.kitti_columns import KittiFormatError
from cod_eval.kitti_dirs import list_frame_ids, read_split

__all__ = ["cp_command", "kitti_command", "main"]

PROGRESS_MIN_FRAMES = 1000  # show a progress bar from this many frames on
HELP_OPTIONS = {"help_option_names": ["-h", "--help"]}


def _split_list(
    values: tuple[str, ...], default: tuple[str, ...], *, option: str
) -> tuple[str, ...]:
    items = [v.strip() for value in values for v in value.split(",") if v.strip()]
    if values and not items:  # "--classes ," named nothing; the default would hide the slip
        raise click.BadParameter(f"{','.join(values)!r} names nothing", param_hint=option)
    return tuple(items) if items else default


def _classes(values: tuple[str, ...]) -> tuple[str, ...]:
    try:
        return normalize_classes(_split_list(values, DEFAULT_CLASSES, option="--classes"))
    except ValueError as err:
        raise click.BadParameter(str(err), param_hint="--classes") from None


def _count_frames(gt_dir: Path, split: Path | None) -> int:
    try:
        return len(read_split(split) if split else list_frame_ids(gt_dir))
    except KittiFormatError:
        return 0  # the loader reports the error properly


@contextmanager
def _progress(console: Console, n: int) -> Iterator[Callable[[int, int], None] | None]:
    if n < PROGRESS_MIN_FRAMES or not console.is_terminal:
        yield None
        return
    columns = (
        TextColumn("reading frames"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
    )
    with Progress(*columns, console=console, transient=True) as bar:
        task = bar.add_task("read", total=n)

        def update(i: int, total: int) -> None:
            if i % 100 == 0 or i == total:
                bar.update(task, completed=i)

        yield update


_gt_arg = click.argument("gt_label_dir", type=click.Path(path_type=Path), metavar="GT_LABEL_DIR")
_res_arg = click.argument("result_dir", type=click.Path(path_type=Path), metavar="RESULT_DIR")
_split_opt = click.option(
    "--split",
    type=click.Path(path_type=Path),
    default=None,
    help="File with one frame id per line (default: every label file).",
)
_classes_opt = click.option(
    "--classes",
    multiple=True,
    help="Classes, comma-separated or repeated (default Car,Pedestrian,Cyclist; also Van, "
    "Truck, Person_sitting).",
)
_json_opt = click.option(
    "--json", "json_out", type=click.Path(path_type=Path), help="Write JSON here."
)
_md_opt = click.option(
    "--markdown",
    "md_out",
    type=click.Path(path_type=Path),
    help="Write a Markdown report here.",
)


@click.command("kitti", context_settings=HELP_OPTIONS)
@_gt_arg
@_res_arg
@_split_opt
@_classes_opt
@click.option(
    "--metrics",
    multiple=True,
    help="Metrics, comma-separated or repeated, from bbox, bev, 3d, aos (default all).",
)
@click.option(
    "--r40/--r11", "r40", default=True, help="AP variant shown in tables (JSON holds both)."
)
@click.option(
    "--overlaps",
    type=click.Choice(["strict", "loose"]),
    default="strict",
    show_default=True,
    help="Minimum overlaps: strict 0.7/0.5/0.5 everywhere, loose 0.5/0.25 for BEV/3D.",
)
@_json_opt
@_md_opt
@click.option(
    "--plot-dir",
    type=click.Path(path_type=Path),
    help="Write precision-recall PNGs here (needs cod-eval[plot]: matplotlib).",
)
def kitti_command(
    gt_label_dir: Path,
    result_dir: Path,
    split: Path | None,
    classes: tuple[str, ...],
    metrics: tuple[str, ...],
    r40: bool,
    overlaps: str,
    json_out: Path | None,
    md_out: Path | None,
    plot_dir: Path | None,
) -> None:
    """KITTI object AP (official devkit protocol) of RESULT_DIR against GT_LABEL_DIR.

    RESULT_DIR holds one KITTI result file (16 columns) per frame, directly or in data/.
    """
    from cod_eval.evaluate import evaluate_kitti
    from cod_eval.report import kitti_tables, write_json, write_markdown

    chosen = _split_list(metrics, METRICS, option="--metrics")
    bad = [m for m in chosen if m not in METRICS]
    if bad:
        raise click.BadParameter(
            f"unknown metric(s) {', '.join(bad)}; use {', '.join(METRICS)}", param_hint="--metrics"
        )
    check_targets(json_out, md_out, plot_dir)
    console = Console(stderr=True)
    variant = "R40" if r40 else "R11"
    with (
        clean_errors() as collected,
        _progress(console, _count_frames(gt_label_dir, split)) as on_frame,
    ):
        result = evaluate_kitti(
            gt_label_dir,
            result_dir,
            split=split,
            classes=_classes(classes),
            metrics=chosen,
            overlaps=overlaps,
            on_frame=on_frame,
        )
    print_messages(result, collected)

    def write() -> None:
        if json_out:
            write_json(json_out, result)
        if md_out:
            write_markdown(md_out, result, variant=variant)
        if plot_dir:
            from cod_eval.plots import write_pr_curves

            write_pr_curves(result, plot_dir)

    write_reports(write)
    out = Console()
    for table in kitti_tables(result, variant=variant):
        out.print(table)


@click.command("cp", context_settings=HELP_OPTIONS)
@_gt_arg
@_res_arg
@_split_opt
@_classes_opt
# an overlap of 0 would pair boxes that do not overlap at all
@click.option(
    "--iou-3d", type=click.FloatRange(0, 1, min_open=True), default=0.5, show_default=True
)
@click.option(
    "--iou-2d", type=click.FloatRange(0, 1, min_open=True), default=0.5, show_default=True
)
@click.option(
    "--score-threshold",
    type=float,
    default=None,
    callback=finite_threshold,
    help="Drop result lines scoring below this (a finite number).",
)
@click.option(
    "--difficulty",
    type=click.Choice(DIFFICULTIES),
    default=None,
    help="Only ground truth within this KITTI difficulty.",
)
@_json_opt
@_md_opt
def cp_command(
    gt_label_dir: Path,
    result_dir: Path,
    split: Path | None,
    classes: tuple[str, ...],
    iou_3d: float,
    iou_2d: float,
    score_threshold: float | None,
    difficulty: str | None,
    json_out: Path | None,
    md_out: Path | None,
) -> None:
    """Consistency Precision (CP) of RESULT_DIR against GT_LABEL_DIR.

    Per frame and class, result lines and ground-truth objects are matched one-to-one
    (Hungarian algorithm on 3D IoU, pairs below --iou-3d dropped). A matched pair is a
    true consistent detection (TCD) when its 2D boxes also overlap by at least --iou-2d:
    the camera and LiDAR views agree on the object. CP = 100 * TCD / ground-truth objects;
    TCD/results is the same count over the result lines (a precision).
    """
    from cod_eval.evaluate import evaluate_cp
    from cod_eval.report import cp_tables, write_json, write_markdown

    check_targets(json_out, md_out)
    console = Console(stderr=True)
    with (
        clean_errors() as collected,
        _progress(console, _count_frames(gt_label_dir, split)) as on_frame,
    ):
        result = evaluate_cp(
            gt_label_dir,
            result_dir,
            split=split,
            classes=_classes(classes),
            iou_3d=iou_3d,
            iou_2d=iou_2d,
            score_threshold=score_threshold,
            difficulty=difficulty,
            on_frame=on_frame,
        )
    print_messages(result, collected)

    def write() -> None:
        if json_out:
            write_json(json_out, result)
        if md_out:
            write_markdown(md_out, result)

    write_reports(write)
    out = Console()
    for table in cp_tables(result):
        out.print(table)


@click.command("bench", context_settings=HELP_OPTIONS)
@click.argument("fixture_dir", type=click.Path(file_okay=False, exists=True, path_type=Path))
@click.option("--frames", type=click.IntRange(1), default=3769, show_default=True)
@click.option("--repeats", type=click.IntRange(1), default=5, show_default=True)
def bench_command(fixture_dir: Path, frames: int, repeats: int) -> None:
    """Time the full protocol + CP on FIXTURE_DIR (label_2/, results/data/) tiled to --frames."""
    from cod_eval.benchmark import run_benchmark

    with clean_errors():
        report = run_benchmark(fixture_dir, n_frames=frames, repeats=repeats)
    click.echo(json.dumps(report, indent=2))


@click.group(name="cod-eval", context_settings=HELP_OPTIONS)
@click.version_option(__version__, prog_name="cod-eval")
def main() -> None:
    """KITTI AP (official devkit protocol) and Consistency Precision, without torch."""


main.add_command(kitti_command)
main.add_command(cp_command)
main.add_command(bench_command)
