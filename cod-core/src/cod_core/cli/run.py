"""``cod run``: the consistency benchmark end to end — data, training, prediction, evaluation, report."""

from __future__ import annotations

import json
import sys
from dataclasses import replace
from pathlib import Path

import click


def default_out(
    detector: str,
    *,
    dataset: str,
    preset: str,
    quick: bool,
    data_seed: int = 0,
    class_balanced: bool = False,
    train_crop: str = "noisy",
) -> Path:
    """``runs/<detector>``, with ``-<dataset>``, ``-<preset>``, ``-data<seed>``, ``-balanced``,
    ``-given-crop`` and ``-quick`` where not the default."""
    name = detector
    if dataset != "kitti":
        name += f"-{dataset}"
    if preset != "tiny":
        name += f"-{preset}"
    if data_seed:
        name += f"-data{data_seed}"
    if class_balanced:
        name += "-balanced"
    if train_crop != "noisy":
        name += f"-{train_crop}-crop"
    if quick:
        name += "-quick"
    return Path("runs") / name


def _print_paths(outputs: dict, console) -> None:
    console.print(f"report:  {outputs['report_md']}")
    console.print(f"json:    {outputs['report_json']}")
    plots = outputs.get("precision-recall plots") or []
    if plots:
        console.print(f"plots:   {Path(plots[0]).parent} ({len(plots)} files)")
    gallery = outputs.get("gallery") or []
    if gallery:
        console.print(f"gallery: {Path(gallery[0]).parent} ({len(gallery)} frames)")


def _make_run(settings, out: Path, resume: bool):
    from cod_core.benchmark.plan import detector_is_trainable, make_plan
    from cod_core.benchmark.stages import BenchmarkRun

    plan = make_plan(
        settings, detector_trainable=detector_is_trainable(settings.detector, settings.preset)
    )
    return BenchmarkRun(plan=plan, root=out, resume=resume)


def _finish_run(run, console, *, show_tables: bool = True):
    """The run's remaining stages, then its tables and verdicts (from report.json, so a second
    call over a finished run shows the same tables); only the verdicts with ``show_tables``
    false (one seed of ``--seeds N``)."""
    from cod_core.benchmark.claims import Verdict
    from cod_core.benchmark.report import print_results
    from cod_core.benchmark.tables import TableData

    outputs = run.run()
    report = json.loads(Path(outputs["report_json"]).read_text(encoding="utf-8"))
    tables = [TableData.from_dict(key, t) for key, t in report["tables"].items()]
    verdicts = [Verdict.from_dict(c) for c in report["claims"]]
    if not show_tables:
        console.print(f"[bold]seed {run.plan.settings.seed}[/bold] ({run.root})")
    # one seed of --seeds N: the hint comes once, under the mean's verdicts
    print_results(console, run.plan, tables if show_tables else [], verdicts, hint=show_tables)
    return outputs


def _summarize_seeds(seed_runs, out: Path, console):
    """``out/report.md`` / ``report.json`` over the seeds' runs, printed; returns the mean
    scores and the paths."""
    from cod_core.benchmark.report import print_results
    from cod_core.benchmark.seed_summary import write_seed_summary

    tables, verdicts, mean, paths = write_seed_summary(out, seed_runs)
    console.print(f"[bold]mean over {len(seed_runs)} seeds[/bold]")
    print_results(console, seed_runs[0].plan, tables, verdicts, seeds=len(seed_runs))
    return mean, paths


@click.command("run")
@click.option(
    "--detector",
    default="pillarnet",
    show_default=True,
    help="a registered 3D detector (`cod detectors`), or `all` for the four built-in ones",
)
@click.option(
    "--dataset", type=click.Choice(["kitti", "dair-v2x-i"]), default="kitti", show_default=True
)
@click.option(
    "--data-root",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="a real dataset root; default: synthetic data generated once into $COD_CACHE (~/.cache/cod)",
)
@click.option("--preset", type=click.Choice(["tiny", "kitti"]), default="tiny", show_default=True)
@click.option(
    "--epochs",
    type=click.IntRange(min=1),
    default=None,
    help="epochs per model (default: tiny 8, pillarnet's tiny 12; kitti 80)",
)
@click.option(
    "--out",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="run directory (default runs/<detector>)",
)
@click.option(
    "--resume", is_flag=True, help="continue an interrupted training from its last checkpoint"
)
@click.option(
    "--ablation", is_flag=True, help="also train COD without calibration-noise augmentation"
)
@click.option(
    "--devices", type=click.IntRange(min=1), default=1, show_default=True, help="GPUs per training"
)
@click.option(
    "--quick", is_flag=True, help="a smoke look (~3 min): a few frames and steps, not the benchmark"
)
@click.option(
    "--shared-image-head",
    is_flag=True,
    help="matching pairs with COD's own top-k image branch instead of a separate RT-DETR",
)
@click.option(
    "--class-balanced",
    is_flag=True,
    help="train every model on class-balanced frames (CBGS: a rare class's frames drawn more "
    "often; the steps stay the same)",
)
@click.option(
    "--train-crop",
    type=click.Choice(["noisy", "given"]),
    default="noisy",
    show_default=True,
    help="how COD's training crops the points to the camera's view under its noise: through the "
    "noisy calibration, or through the files' (given: its 3D branch then trains as the detector "
    "alone, bit for bit on a CPU; a study, not the default)",
)
@click.option("--seed", type=int, default=0, show_default=True, help="training and noise seed")
@click.option(
    "--seeds",
    type=click.IntRange(min=1),
    default=1,
    show_default=True,
    help="run the benchmark under N seeds (--seed, --seed+1, …; one run each in "
    "<out>/seed-S/) and judge the claims on their mean; N times the training time",
)
@click.option(
    "--data-seed",
    type=int,
    default=0,
    show_default=True,
    help="seed of the synthetic data (the benchmark's is 0; budgets were chosen on another)",
)
def run(
    detector: str,
    dataset: str,
    data_root: Path | None,
    preset: str,
    epochs: int | None,
    out: Path | None,
    resume: bool,
    ablation: bool,
    devices: int,
    quick: bool,
    shared_image_head: bool,
    class_balanced: bool,
    train_crop: str,
    seed: int,
    seeds: int,
    data_seed: int,
) -> None:
    """Train COD and its baselines, predict the validation split under calibration noise,
    evaluate, and write the paper's tables, claims, plots and a gallery into the run directory.

    Stages (data, train, predict, evaluate, report) are resumable: run the same command again
    to continue after an interruption; finished stages are skipped.
    """
    from rich.console import Console

    from cod_core.benchmark.plan import BUILTIN_DETECTORS, RunSettings
    from cod_core.benchmark.processes import JobFailedError
    from cod_core.errors import CodInputError, UnknownPluginError
    from cod_core.plugins import get_detector

    # the accuracy tables are 13 columns wide: do not squeeze them into 80 columns when piped
    console = Console() if sys.stdout.isatty() else Console(width=150)
    detectors = list(BUILTIN_DETECTORS) if detector == "all" else [detector]
    try:
        for name in detectors:
            get_detector(name)
    except UnknownPluginError as exc:
        click.echo(f"error: {exc}", err=True)
        sys.exit(1)
    base_out = out or default_out(
        detector,
        dataset=dataset,
        preset=preset,
        quick=quick,
        data_seed=data_seed,
        class_balanced=class_balanced,
        train_crop=train_crop,
    )
    from cod_core.benchmark.run_directory import check_run_folder
    from cod_core.benchmark.seed_summary import check_seed_layout, seed_folder, training_seeds

    seed_list = training_seeds(seed, seeds)
    per_detector = {}  # name -> [(run, outputs)] per seed
    try:
        check_run_folder(base_out)
        # each detector's folder: its run, or its seeds' runs and their summary
        detector_outs = {n: base_out / n if detector == "all" else base_out for n in detectors}
        runs = []
        for name, detector_out in detector_outs.items():
            check_seed_layout(detector_out, seed_list)
            settings = RunSettings(
                detector=name,
                dataset=dataset,
                data_root=data_root,
                preset=preset,
                epochs=epochs,
                ablation=ablation,
                devices=devices,
                quick=quick,
                shared_image_head=shared_image_head,
                class_balanced=class_balanced,
                train_crop=train_crop,
                seed=seed,
                data_seed=data_seed,
            )
            for one_seed in seed_list:
                run_out = seed_folder(detector_out, one_seed) if seeds > 1 else detector_out
                runs.append(_make_run(replace(settings, seed=one_seed), run_out, resume))
        if len(runs) > 1:
            from cod_core.benchmark.side_by_side import train_side_by_side

            # every distinct training once, on both slots (one RT-DETR for the detectors
            # trained alike: without a recipe or a length of their own)
            train_side_by_side(runs)
        for one in runs:
            name = one.plan.settings.detector
            outputs = _finish_run(one, console, show_tables=seeds == 1)
            per_detector.setdefault(name, []).append((one, outputs))
        detector_scores, detector_reports, detector_recipes, detector_steps = {}, {}, {}, {}
        for name, finished in per_detector.items():
            if seeds > 1:
                detector_scores[name], paths = _summarize_seeds(
                    [r for r, _o in finished], detector_outs[name], console
                )
                detector_reports[name] = paths[1]
                console.print(f"seeds:   {paths[0]}")
            else:
                ((one, _o),) = finished
                detector_scores[name] = one.load_scores()
                detector_reports[name] = one.root / "report.json"
            detector_recipes[name] = finished[0][0].plan.recipe
            detector_steps[name] = finished[0][0].plan.budget.cod_steps
        if detector == "all":
            from cod_core.benchmark.combined import write_combined_report

            table, paths = write_combined_report(
                base_out,
                detector_scores,
                detector_reports,
                seeds=seeds,
                recipes=detector_recipes,
                steps=detector_steps,
            )
            console.print(table.to_rich())
            console.print(f"combined: {paths[0]}")
    except (CodInputError, JobFailedError) as exc:
        click.echo(f"error: {exc}", err=True)
        sys.exit(1)
    except OSError as exc:  # a folder that cannot be made (--out under a file, COD_CACHE)
        where = f"{exc.filename}: " if exc.filename else ""
        click.echo(f"error: {where}{exc.strerror or exc}", err=True)
        sys.exit(1)
    except KeyboardInterrupt:
        click.echo(
            f"\ninterrupted: finished stages are kept in {base_out}; run the same command again to "
            "continue (add --resume to continue an interrupted training)",
            err=True,
        )
        sys.exit(130)
    for name, finished in per_detector.items():
        for one, outputs in finished:
            if len(per_detector) > 1 or len(finished) > 1:
                label = name + (f", seed {one.plan.settings.seed}" if len(finished) > 1 else "")
                console.print(f"[bold]{label}[/bold]")
            _print_paths(outputs, console)
    if seeds == 1:
        console.print(
            "[dim]one seed: its verdicts move with the seed; --seeds N judges them on the mean of "
            "N seeds and shows the spread[/dim]"
        )
