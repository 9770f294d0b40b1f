"""``cod run --seeds N``: the benchmark under N seeds (trainings, noise draws), its summary.

One training is one draw. On the default synthetic set, PillarNet trained alone with only its
training seed changed moves its Car 3D AP over 13 points and projection's Car Bbox AP over 24
(README, "How much one training varies"): more than the margins of the claims. So a verdict of
one seed says little about the method; ``--seeds N`` runs the benchmark under the seeds
``seed, seed + 1, …`` (each seed draws the trainings and the calibration noise) and judges the
claims on the mean over them.

Every seed is a complete run of its own in ``<out>/seed-<S>/`` (the same held-out frames, its
own trainings, predictions, report and gallery; resumable like any run). This module writes
``<out>/report.md`` and ``<out>/report.json`` from those runs:

- the paper's tables on the mean over the seeds (every score averaged element-wise);
- the spread of every number a claim reads: each seed's value, mean, standard deviation
  (n - 1), min and max;
- each claim and floor judged on the mean scores, with the seeds it holds in;
- a table of every seed's verdicts.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from cod_core.benchmark.claims import (
    CLEAN_BBOX_ALLOWANCE,
    DAIR_COLLAPSE_RATIO,
    FLOOR_3D,
    FLOOR_BBOX,
    JOINT_3D_ALLOWANCE,
    NOISY_BBOX_RATIO,
    Verdict,
    car_3d_ap,
    car_bbox_ap,
    has_ground_truth,
    run_verdicts,
)
from cod_core.benchmark.plan import CLASS_NAMES, recipe_line
from cod_core.benchmark.report import QUICK_BANNER, claims_markdown, package_versions
from cod_core.benchmark.run_directory import atomic_write_json, atomic_write_text
from cod_core.benchmark.scoring import cp_value
from cod_core.benchmark.stages import SettingsMismatchError
from cod_core.benchmark.table_cells import fmt
from cod_core.benchmark.tables import TableData, run_tables

if TYPE_CHECKING:
    from cod_core.benchmark.stages import BenchmarkRun

Scores = Mapping[str, Mapping[str, Any]]


def training_seeds(first: int, count: int) -> list[int]:
    """The seeds of ``--seed first --seeds count``: ``first, first + 1, …``."""
    if count < 1:
        raise ValueError(f"--seeds must be at least 1, got {count}")
    return [first + i for i in range(count)]


def seed_folder(base: Path, seed: int) -> Path:
    """Where the run of one training seed lives."""
    return base / f"seed-{seed}"


#: written into ``<out>`` by ``--seeds N``: the folder holds one run per seed, not a run
SEEDS_FILE = "seeds.json"


def check_seed_layout(base: Path, seeds: Sequence[int]) -> None:
    """Refuse to mix a run of one seed and a ``--seeds N`` run in one ``--out`` (their reports
    would overwrite each other); record ``seeds`` in ``base/seeds.json`` for ``--seeds N``."""
    single = base / "run.json"
    multi = (base / SEEDS_FILE).is_file() or any(base.glob("seed-*/run.json"))
    if len(seeds) > 1 and single.is_file():
        raise SettingsMismatchError(
            "holds a run of one seed; use another --out for --seeds N", path=single
        )
    if len(seeds) == 1 and multi:
        raise SettingsMismatchError(
            "holds a --seeds N run (seed-*/ folders); pass --seeds again or use another --out",
            path=base,
        )
    if len(seeds) > 1:
        atomic_write_json(base / SEEDS_FILE, {"seeds": list(seeds)})


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def mean_of(values: Sequence[Any]) -> Any:
    """The element-wise mean of equally shaped score structures (dicts, lists, numbers).

    A number is averaged; None in any seed (the devkit did not evaluate it there) gives None; a
    dict keeps the keys every seed has; lists of one length are averaged element by element;
    anything else (names, messages) is the first seed's.
    """
    first = values[0]
    if any(v is None for v in values):
        return None  # the devkit did not evaluate it in some seed: no mean
    if all(isinstance(v, Mapping) for v in values):
        keys = [k for k in first if all(k in v for v in values)]
        return {k: mean_of([v[k] for v in values]) for k in keys}
    if all(isinstance(v, list) for v in values) and len({len(v) for v in values}) == 1:
        return [mean_of([v[i] for v in values]) for i in range(len(first))]
    if all(_is_number(v) for v in values):
        return math.fsum(float(v) for v in values) / len(values)
    return first


def mean_scores(per_seed: Sequence[Scores]) -> dict[str, Any]:
    """Every prediction's scores averaged over the seeds (:func:`mean_of`)."""
    return mean_of([dict(s) for s in per_seed])


#: (label, getter) of one number a claim or floor reads
ClaimNumber = tuple[str, Callable[[Scores], float | None]]


def _bbox(prediction: str) -> Callable[[Scores], float]:
    return lambda s: car_bbox_ap(s[prediction])


def _ap3d(prediction: str) -> Callable[[Scores], float]:
    return lambda s: car_3d_ap(s[prediction])


def _cp(prediction: str, class_name: str) -> Callable[[Scores], float | None]:
    """CP of one class; None (n/a) where the class has no ground truth."""
    return lambda s: (
        cp_value(s[prediction], class_name) if has_ground_truth(s[prediction], class_name) else None
    )


def _minus(a: Callable[[Scores], float | None], b: Callable[[Scores], float | None], *,
           times: float = 1.0, plus: float = 0.0) -> Callable[[Scores], float | None]:  # fmt: skip
    """A claim's margin; None (n/a) where both numbers are 0: the claim is then UNTESTED
    (nothing detected, or no ground truth), as :mod:`cod_core.benchmark.claims` judges it."""

    def margin(s: Scores) -> float | None:
        x, y = a(s), b(s)
        if x is None or y is None or (x == 0 and y == 0):
            return None
        return x - times * y + plus

    return margin


def _floor(a: Callable[[Scores], float], floor: float) -> Callable[[Scores], float]:
    return lambda s: a(s) - floor


def claim_numbers(dataset: str) -> list[ClaimNumber]:
    """The numbers the claims and floors of ``dataset`` are judged on (Car moderate; Bbox AP at
    IoU 0.7, 3D AP at IoU 0.5; CP per class), in the order the claims read them, then each rule's
    margin: ``>= 0`` where it holds (a ratio rule as ``COD - ratio x projection``), so the margin's
    spread over seeds says whether one seed's verdict can flip."""
    if dataset == "dair-v2x-i":
        cod, proj = _bbox("cod-none"), _bbox("projection-none")
        out: list[ClaimNumber] = [("COD Bbox AP Car", cod), ("projection Bbox AP Car", proj)]
        for c in CLASS_NAMES:
            out += [(f"COD CP {c}", _cp("cod-none", c)),
                    (f"matching CP {c}", _cp("matching-none", c))]  # fmt: skip
        out.append(
            (f"margin: COD - {DAIR_COLLAPSE_RATIO:g} x projection Bbox AP Car",
             _minus(cod, proj, times=DAIR_COLLAPSE_RATIO))
        )  # fmt: skip
        out += [(f"margin: COD - matching CP {c}",
                 _minus(_cp("cod-none", c), _cp("matching-none", c))) for c in CLASS_NAMES]  # fmt: skip
        return out
    noisy_cod, noisy_proj = _bbox("cod-paper"), _bbox("projection-paper")
    out = [
        ("paper noise: COD Bbox AP Car", noisy_cod),
        ("paper noise: projection Bbox AP Car", noisy_proj),
    ]
    for c in CLASS_NAMES:
        out += [(f"paper noise: COD CP {c}", _cp("cod-paper", c)),
                (f"paper noise: matching CP {c}", _cp("matching-paper", c))]  # fmt: skip
    clean_cod, clean_proj = _bbox("cod-none"), _bbox("projection-none")
    cod3d, alone3d = _ap3d("cod-none"), _ap3d("projection-none")
    out += [
        ("noise-free: COD Bbox AP Car", clean_cod),
        ("noise-free: projection Bbox AP Car", clean_proj),
        ("COD 3D AP Car (IoU 0.5)", cod3d),
        ("detector alone 3D AP Car (IoU 0.5)", alone3d),
        (f"margin: paper noise, COD - {NOISY_BBOX_RATIO:g} x projection Bbox AP Car",
         _minus(noisy_cod, noisy_proj, times=NOISY_BBOX_RATIO)),
    ]  # fmt: skip
    out += [(f"margin: paper noise, COD - matching CP {c}",
             _minus(_cp("cod-paper", c), _cp("matching-paper", c))) for c in CLASS_NAMES]  # fmt: skip
    out += [
        (f"margin: noise-free, COD - projection Bbox AP Car + {CLEAN_BBOX_ALLOWANCE:g}",
         _minus(clean_cod, clean_proj, plus=CLEAN_BBOX_ALLOWANCE)),
        (f"margin: COD - alone 3D AP Car + {JOINT_3D_ALLOWANCE:g}",
         _minus(cod3d, alone3d, plus=JOINT_3D_ALLOWANCE)),
        (f"margin: floor, COD Bbox AP Car - {FLOOR_BBOX:g}", _floor(clean_cod, FLOOR_BBOX)),
        (f"margin: floor, COD 3D AP Car - {FLOOR_3D:g}", _floor(cod3d, FLOOR_3D)),
    ]  # fmt: skip
    return out


def spread(values: Sequence[float | None]) -> dict[str, float | None]:
    """Mean, sample standard deviation (None for one value), min and max, over the values
    that are not None (n/a: an untested margin, a class without ground truth)."""
    values = [v for v in values if v is not None]
    if not values:
        return {"mean": None, "std": None, "min": None, "max": None}
    mean = math.fsum(values) / len(values)
    std = (
        math.sqrt(math.fsum((v - mean) ** 2 for v in values) / (len(values) - 1))
        if len(values) > 1
        else None
    )
    return {"mean": mean, "std": std, "min": min(values), "max": max(values)}


def spread_table(
    seeds: Sequence[int],
    numbers: Sequence[str],
    values: Sequence[Sequence[float]],
    on_mean: Sequence[float] | None = None,
) -> TableData:
    """``values[i][j]``: number ``numbers[i]`` of seed ``seeds[j]``; ``on_mean[i]``: the number
    read from the mean scores, as the claims read it (default: the mean of ``values[i]``)."""
    rows = []
    for i, (label, per_seed) in enumerate(zip(numbers, values)):
        s = spread(per_seed)
        mean = s["mean"] if on_mean is None else on_mean[i]
        rows.append((label, *(fmt(v) for v in per_seed), fmt(mean), fmt(s["std"]),
                     f"{fmt(s['min'])}–{fmt(s['max'])}"))  # fmt: skip
    return TableData(
        key="seed_spread",
        title=f"The claims' numbers over {len(seeds)} seeds",
        columns=("number", *(f"seed {s}" for s in seeds), "mean", "std", "min–max"),
        rows=tuple(rows),
        caption="percent, held-out validation frames; AP: moderate, R40; CP: IoU 0.5 in 3D and "
        "2D; mean: read from the mean scores as the claims read it; only the seed differs "
        "between columns (training and calibration-noise draws; same data, same frames); "
        "std with n - 1; a margin >= 0 holds; n/a: a class without ground truth, or a margin "
        "whose two numbers are both 0 (nothing detected: the claim is UNTESTED there, and the "
        "spread is over the other seeds)",
    )


def _by_key(per_seed: Sequence[Sequence[Verdict]]) -> list[dict[str, Verdict]]:
    return [{v.key: v for v in verdicts} for verdicts in per_seed]


def seed_verdict_table(
    seeds: Sequence[int], keys: Sequence[Verdict], per_seed: Sequence[Sequence[Verdict]]
) -> TableData:
    """PASS / FAIL of every claim and floor of ``keys`` in every seed ("-": not in that seed's
    report)."""
    lookup = _by_key(per_seed)
    rows = []
    for claim in keys:
        labels = [v[claim.key].label if claim.key in v else "-" for v in lookup]
        rows.append((f"{claim.kind}: {claim.key}", *labels, f"{labels.count('PASS')}/{len(seeds)}"))
    return TableData(
        key="seed_verdicts",
        title="Every seed's verdicts",
        columns=("claim / floor", *(f"seed {s}" for s in seeds), "holds"),
        rows=tuple(rows),
        caption="each seed's own run judged alone, as its report.md in seed-<S>/ says",
    )


def mean_verdicts(
    seeds: Sequence[int], on_mean: Sequence[Verdict], per_seed: Sequence[Sequence[Verdict]]
) -> list[Verdict]:
    """The claims judged on the mean scores, each saying in which seeds it holds alone."""
    lookup = _by_key(per_seed)
    out = []
    for verdict in on_mean:
        untested = [
            s for s, v in zip(seeds, lookup) if verdict.key in v and v[verdict.key].untested
        ]
        failing = [
            s
            for s, v in zip(seeds, lookup)
            if not (verdict.key in v and (v[verdict.key].passed or v[verdict.key].untested))
        ]
        held = len(seeds) - len(failing) - len(untested)
        why = [f"fails in seed {', '.join(map(str, failing))}"] if failing else []
        why += [f"untested in seed {', '.join(map(str, untested))}"] if untested else []
        note = f"holds in {held} of {len(seeds)} seeds" + (f" ({'; '.join(why)})" if why else "")
        out.append(
            replace(
                verdict,
                statement=f"{verdict.statement} [mean over {len(seeds)} seeds]",
                numbers=f"{verdict.numbers}; {note}",
            )
        )
    return out


def _reported_verdicts(run: BenchmarkRun) -> list[Verdict]:
    """The verdicts the run's own report.json states."""
    report = json.loads((run.root / "report.json").read_text(encoding="utf-8"))
    return [Verdict.from_dict(c) for c in report["claims"]]


def summarize_seeds(
    runs: Sequence[BenchmarkRun],
) -> tuple[list[TableData], list[Verdict], dict[str, Any]]:
    """Tables (the run's tables on the mean scores, then the spread and the verdicts per seed),
    the verdicts on the mean, and the mean scores of finished ``runs`` (one per seed)."""
    plan = runs[0].plan
    seeds = [run.plan.settings.seed for run in runs]
    per_seed_scores = [run.load_scores() for run in runs]
    # the ceilings project the ground truth through each seed's noise draws: averaged like scores
    per_seed_ceilings = [run.load_ceilings() for run in runs]
    ceilings = None if None in per_seed_ceilings else mean_of(per_seed_ceilings)
    per_seed_verdicts = [_reported_verdicts(run) for run in runs]
    mean = mean_scores(per_seed_scores)
    tag = f" — mean over {len(seeds)} seeds ({', '.join(map(str, seeds))})"
    tables = [replace(t, title=t.title + tag) for t in run_tables(plan, mean, ceilings=ceilings)]
    numbers = claim_numbers(plan.settings.dataset)
    values = [[get(s) for s in per_seed_scores] for _label, get in numbers]
    on_mean = run_verdicts(plan, mean, ceilings=ceilings)
    tables += [
        spread_table(
            seeds, [label for label, _g in numbers], values, [g(mean) for _l, g in numbers]
        ),
        seed_verdict_table(seeds, on_mean, per_seed_verdicts),
    ]
    return tables, mean_verdicts(seeds, on_mean, per_seed_verdicts), mean


def write_seed_summary(
    root: Path, runs: Sequence[BenchmarkRun]
) -> tuple[list[TableData], list[Verdict], dict[str, Any], tuple[Path, Path]]:
    """``root/report.md`` and ``root/report.json`` over the finished runs of every seed."""
    tables, verdicts, mean = summarize_seeds(runs)
    seeds = [run.plan.settings.seed for run in runs]
    s = runs[0].plan.settings
    lines = [
        f"# cod run — {s.detector} on {s.dataset}, {len(seeds)} seeds",
        "",
        *([f"> **{QUICK_BANNER}**", ""] if s.quick else []),
        "Every model was trained once per seed (the seed also draws the calibration noise); the "
        f"data and the held-out frames are the same in every seed (data seed {s.data_seed}). The "
        "claims are judged on the mean.",
        "",
        *(
            [f"Training recipe of every model: {recipe_line(runs[0].plan.recipe)}.", ""]
            if runs[0].plan.recipe
            else []
        ),
        "## Claims and floors",
        "",
    ]
    lines += claims_markdown(runs[0].plan, verdicts, seeds=len(runs))
    lines += ["", "## Tables", ""] + [t.to_markdown() for t in tables]
    lines += ["## Per seed", "", "| seed | report | " + " | ".join(_STAGES) + " | trained |",
              "|---|---|" + "---:|" * len(_STAGES) + "---|"]  # fmt: skip
    for run in runs:
        timings = run.dir.stage_seconds()
        cells = [f"{timings[k]:.0f} s" if k in timings else "-" for k in _STAGES]
        pooled = (run.dir.read_marker("train") or {}).get("pooled_with") or []
        how = f"in one pool with {', '.join(pooled)}" if len(pooled) > 1 else "on its own"
        lines.append(
            f"| {run.plan.settings.seed} | `{run.root / 'report.md'}` | "
            + " | ".join(cells)
            + f" | {how} |"
        )
    lines += ["", "A train stage run as one pool has the pool's time. Each seed's report.md also "
              "has its plots, gallery and branch-weight table.", "", "## Package versions", ""]  # fmt: skip
    versions = package_versions()
    lines += [f"- {name} {ver}" for name, ver in versions.items()]
    md = atomic_write_text(root / "report.md", "\n".join(lines) + "\n")
    js = atomic_write_json(
        root / "report.json",
        {
            "seeds": seeds,
            "benchmark": not s.quick,
            "note": QUICK_BANNER if s.quick else None,
            "plan": runs[0].plan.to_dict(),
            "claims": [v.to_dict() for v in verdicts],
            "tables": {t.key: t.to_dict() for t in tables},
            "mean_scores": mean,
            "runs": {str(run.plan.settings.seed): str(run.root / "report.json") for run in runs},
            "versions": versions,
        },
    )
    return tables, verdicts, mean, (md, js)


_STAGES = ("data", "train", "predict", "evaluate", "report")

__all__ = [
    "SEEDS_FILE",
    "check_seed_layout",
    "claim_numbers",
    "mean_of",
    "mean_scores",
    "mean_verdicts",
    "seed_folder",
    "spread",
    "spread_table",
    "summarize_seeds",
    "training_seeds",
    "write_seed_summary",
]
