"""``report.md`` and ``report.json`` of a run, and the same tables and verdicts on the terminal."""

from __future__ import annotations

import platform
import sys
from collections.abc import Mapping, Sequence
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

from rich.console import Console

from cod_core.benchmark.claims import Verdict
from cod_core.benchmark.plan import NOISE_TITLES, RunPlan
from cod_core.benchmark.run_directory import atomic_write_json, atomic_write_text
from cod_core.benchmark.tables import TableData

PACKAGES = (
    "cod-core",
    "cod-eval",
    "cod-datasets",
    "cod-detectors",
    "torch",
    "numpy",
    "scipy",
    "rich",
)
QUICK_BANNER = "QUICK RUN (--quick): a smoke look with a few frames and steps; these numbers are NOT the benchmark."

UNTESTED_NOTE = (
    "UNTESTED: the numbers a claim compares are all 0 (nothing detected, or no ground truth of "
    "the class), so its rule holds or fails without telling anything; it is neither PASS nor FAIL."
)


def package_versions() -> dict[str, str]:
    """Versions of COD's packages and of its main dependencies, and of Python."""
    found = {"python": sys.version.split()[0], "platform": platform.platform()}
    for name in PACKAGES:
        try:
            found[name] = version(name)
        except PackageNotFoundError:
            continue
    return found


def noise_definitions() -> dict[str, dict[str, float]]:
    """Standard deviations of every noise setting (the engine's presets)."""
    from cod_core.engine.noise import NOISE_PRESETS

    return {
        name: {"rotation_std_rad": rot, "translation_std_m": trans}
        for name, (rot, trans) in NOISE_PRESETS.items()
        if name in NOISE_TITLES
    }


def _seconds(value: float) -> str:
    return f"{value / 60:.1f} min" if value >= 90 else f"{value:.1f} s"


def verdict_lines(verdicts: Sequence[Verdict]) -> list[str]:
    return [f"[{v.label}] {v.kind}: {v.statement} — {v.shown_numbers}" for v in verdicts]


def floor_hint(plan: RunPlan, verdicts: Sequence[Verdict], *, seeds: int = 1) -> str | None:
    """What a user can do when a floor failed: the budget the floors were read after, and the
    options that train longer (``--epochs``) or, for one seed, show how much the seed decides
    (``--seeds``). None when every floor held, or in a ``--quick`` run (not the benchmark).
    The epochs are named on the synthetic data only, whose train split the budget counts."""
    floors = [v for v in verdicts if v.kind == "floor"]
    failed = [v for v in floors if v.failed]
    if not failed or plan.settings.quick:
        return None
    budget = plan.budget
    read_after = f"{budget.cod_steps} steps of COD"
    if plan.settings.data_root is None:
        read_after += f" ({budget.cod_epochs:g} epochs of {budget.train_frames} frames)"
    seed_part = "" if seeds > 1 else "; --seeds N shows how much one training seed decides"
    return (
        f"{len(failed)} of {len(floors)} floors failed after {read_after}: a floor also reads "
        f"whether the trainings converged in the budget. --epochs N trains every model longer"
        f"{seed_part} (the README's 'How long PillarNet needs to train' measures it for "
        "PillarNet)."
    )


def joint_3d_hint(plan: RunPlan, verdicts: Sequence[Verdict], *, seeds: int = 1) -> str | None:
    """What a failed "3D AP within 3 points of the detector alone" claim compares: by default two
    trainings that differ only in the crop of the points under calibration noise, whose gap one
    training seed moves by more than the allowance; with ``--train-crop given`` one detector, so
    the gap is the fused scores' own. None when the claim held or in a ``--quick`` run."""
    failed = [v for v in verdicts if v.key == "joint_3d_gap" and v.failed]
    if not failed or plan.settings.quick:
        return None
    if "lidar" not in {t.name for t in plan.trainings}:  # a detector with nothing to train
        return "The 3D claim failed against COD's own 3D branch: the gap is its fused scores' own."
    if plan.settings.train_crop == "given":
        return (
            "The 3D claim failed with COD's 3D branch trained as the detector alone "
            "(--train-crop given; on a CPU bit for bit, the branch-weight table): the gap is "
            "COD's fused scores' own."
        )
    seed_part = "; --seeds N judges it on the mean of N seeds" if seeds == 1 else ""
    return (
        "The 3D claim reads COD's fused 3D scores against the detector trained alone, and COD's "
        "3D branch differs from that detector only in the crop of its training points under "
        "calibration noise (it gets no gradient from the image side; the branch-weight table, and "
        "the claim's raw-branch number). On the synthetic data one training seed moved that gap "
        "by more than the 3 points allowed (README: 'Why COD's 3D branch and the detector alone "
        f"differ at all'){seed_part}. --train-crop given removes the crop's difference; on data "
        "seed 1 it lowered COD's Cyclist CP under noise (README: 'The given crop')."
    )


def verdict_hints(plan: RunPlan, verdicts: Sequence[Verdict], *, seeds: int = 1) -> list[str]:
    """:func:`floor_hint` and :func:`joint_3d_hint`, those that apply."""
    hints = (floor_hint(plan, verdicts, seeds=seeds), joint_3d_hint(plan, verdicts, seeds=seeds))
    return [h for h in hints if h]


def claims_markdown(plan: RunPlan, verdicts: Sequence[Verdict], *, seeds: int = 1) -> list[str]:
    """report.md's lines under "## Claims and floors": every verdict, then :func:`verdict_hints`."""
    lines = [f"- **{v.label}** ({v.kind}) {v.statement}: {v.shown_numbers}" for v in verdicts]
    if any(v.untested for v in verdicts):
        lines += ["", UNTESTED_NOTE]
    for hint in verdict_hints(plan, verdicts, seeds=seeds):
        lines += ["", hint]
    return lines


def print_results(
    console: Console,
    plan: RunPlan,
    tables: Sequence[TableData],
    verdicts: Sequence[Verdict],
    *,
    seeds: int = 1,
    hint: bool = True,
) -> None:
    """The tables, then every claim and floor with PASS / FAIL and, with ``hint``,
    :func:`verdict_hints`; ``seeds``: how many training seeds the verdicts are the mean of."""
    if plan.settings.quick:
        console.print(f"[bold yellow]{QUICK_BANNER}[/bold yellow]")
    for table in tables:
        console.print(table.to_rich())
    for v, line in zip(verdicts, verdict_lines(verdicts)):
        colour = "yellow" if v.untested else "green" if v.passed else "red"
        console.print(f"[{colour}]{line}[/{colour}]", highlight=False)
    if any(v.untested for v in verdicts):
        console.print(f"[yellow]{UNTESTED_NOTE}[/yellow]", highlight=False)
    for line in verdict_hints(plan, verdicts, seeds=seeds) if hint else []:
        console.print(f"[dim]{line}[/dim]", highlight=False)


def report_markdown(
    *,
    plan: RunPlan,
    tables: Sequence[TableData],
    verdicts: Sequence[Verdict],
    timings: Mapping[str, float],
    training_timings: Mapping[str, float],
    data: Mapping[str, Any],
    versions: Mapping[str, str],
    artefacts: Mapping[str, Any],
    trained_in: Mapping[str, str] | None = None,
    pooled_with: Sequence[str] = (),
) -> str:
    """``trained_in``: trainings this run took from another run's folder (the same engine
    config); ``pooled_with``: the detectors whose trainings ran as one pool with this run's."""
    s = plan.settings
    trained_in = trained_in or {}
    out = [
        f"# cod run — {s.detector} on {s.dataset} ({'synthetic' if s.data_root is None else s.data_root})",
        "",
    ]
    if s.quick:
        out += [f"> **{QUICK_BANNER}**", ""]
    out += ["## Claims and floors", ""]
    out += claims_markdown(plan, verdicts)
    out += ["", "## Tables", ""]
    for table in tables:
        out += [table.to_markdown()]
    out += ["## Settings", ""]
    out += [f"- {note}" for note in plan.notes]
    out += [
        f"- preset `{s.preset}`, seed {s.seed} (training and noise draws), data seed {s.data_seed}",
        f"- data: {data.get('root')} — {data.get('train_frames')} train / {data.get('val_frames')} "
        f"validation frames ({data.get('source')})",
        f"- budget: batch size {plan.budget.batch_size}; "
        + ", ".join(f"`{t.name}` {t.steps} steps" for t in plan.trainings),
        "- evaluation: cod-eval, KITTI R40 on the held-out validation split; last checkpoints "
        "(no model selection on the validation split); CP with 3D IoU 0.5 and 2D IoU 0.5",
        "",
        "| model | what | training noise | steps | wall time |",
        "|---|---|---|---:|---:|",
    ]
    for t in plan.trainings:
        wall = training_timings.get(t.name)
        shown = _seconds(wall) if wall is not None else "-"
        if t.name in trained_in:
            shown += f" (trained once, in `{trained_in[t.name]}`)"
        out.append(
            f"| `{t.name}` | {t.description} | {t.calibration_noise} | {t.steps} | {shown} |"
        )
    out += ["", "Calibration noise (standard deviation per axis, seeded per frame):", ""]
    for name, std in noise_definitions().items():
        out.append(
            f"- `{name}` ({NOISE_TITLES[name]}): rotation {std['rotation_std_rad']} rad, "
            f"translation {std['translation_std_m']} m"
        )
    out += ["", "## Timings per stage", "", "| stage | wall time |", "|---|---:|"]
    out += [f"| {name} | {_seconds(sec)} |" for name, sec in timings.items()]
    if len(pooled_with) > 1:
        out += ["", f"The train stage trained the models of {', '.join(pooled_with)} as one pool on "
                "the same slots; its time is the whole pool's."]  # fmt: skip
    out += ["", "## Package versions", ""]
    out += [f"- {name} {ver}" for name, ver in versions.items()]
    out += ["", "## Files", ""]
    for key, value in artefacts.items():
        if isinstance(value, list):
            out.append(
                f"- {key}: {len(value)} files in `{Path(value[0]).parent}`"
                if value
                else f"- {key}: none"
            )
        else:
            out.append(f"- {key}: `{value}`")
    return "\n".join(out) + "\n"


def write_reports(
    run_root: Path,
    *,
    plan: RunPlan,
    tables: Sequence[TableData],
    verdicts: Sequence[Verdict],
    scores: Mapping[str, Mapping[str, Any]],
    timings: Mapping[str, float],
    training_timings: Mapping[str, float],
    data: Mapping[str, Any],
    artefacts: Mapping[str, Any],
    trained_in: Mapping[str, str] | None = None,
    pooled_with: Sequence[str] = (),
) -> tuple[Path, Path]:
    """Write ``report.md`` and ``report.json`` into ``run_root`` (atomically); returns both paths."""
    versions = package_versions()
    markdown = report_markdown(
        plan=plan,
        tables=tables,
        verdicts=verdicts,
        timings=timings,
        training_timings=training_timings,
        data=data,
        versions=versions,
        artefacts=artefacts,
        trained_in=trained_in,
        pooled_with=pooled_with,
    )
    payload = {
        "benchmark": not plan.settings.quick,
        "note": QUICK_BANNER if plan.settings.quick else None,
        "plan": plan.to_dict(),
        "data": dict(data),
        "noise": noise_definitions(),
        "versions": versions,
        "timings_s": dict(timings),
        "training_timings_s": dict(training_timings),
        "trained_in": dict(trained_in or {}),
        "train_pooled_with": list(pooled_with),
        "claims": [v.to_dict() for v in verdicts],
        "tables": {t.key: t.to_dict() for t in tables},
        "scores": dict(scores),
        "artefacts": dict(artefacts),
    }
    md = atomic_write_text(run_root / "report.md", markdown)
    js = atomic_write_json(run_root / "report.json", payload)
    return md, js
