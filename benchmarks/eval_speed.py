"""Speed of cod-eval on KITTI-val size: the fixture tiled to 3,769 frames.

Times the full protocol (bbox, BEV, 3D, AOS × Car, Pedestrian, Cyclist × easy/moderate/hard,
R11 and R40) plus Consistency Precision, in memory and from files, and reports peak memory
and the machine's load. Goal: <= 1.5 s wall on a 2-core CPU, peak memory <= 1 GiB.

    .venv/bin/python benchmarks/eval_speed.py [--fixture ../shared/fixtures/kitti_eval]
                                              [--frames 3769] [--repeats 5] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from cod_eval.benchmark import KITTI_VAL_FRAMES, run_benchmark

GOAL_SECONDS = 1.5
GOAL_MIB = 1024.0
DEFAULT_FIXTURE = Path(__file__).resolve().parents[1].parent / "shared" / "fixtures" / "kitti_eval"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fixture", type=Path, default=DEFAULT_FIXTURE)
    parser.add_argument("--frames", type=int, default=KITTI_VAL_FRAMES)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--json", type=Path, default=None, help="also write the report here")
    args = parser.parse_args(argv)
    if not (args.fixture / "label_2").is_dir():
        print(f"fixture not found: {args.fixture} (pass --fixture)", file=sys.stderr)
        return 2
    report = run_benchmark(args.fixture, n_frames=args.frames, repeats=args.repeats)
    report["goal"] = {"seconds": GOAL_SECONDS, "peak_mib": GOAL_MIB}
    report["meets_goal"] = (
        report["from_files_s"]["median"] <= GOAL_SECONDS
        and max(report["peak_traced_mib"], report["max_rss_mib"]) <= GOAL_MIB
    )
    text = json.dumps(report, indent=2)
    print(text)
    if args.json:
        args.json.write_text(text + "\n")
    mem, files = report["in_memory_s"], report["from_files_s"]
    print(
        f"\n{report['frames']} frames, {report['gt_objects']} GT objects, "
        f"{report['result_lines']} result lines: full protocol + CP "
        f"{mem['median']:.3f} s in memory, {files['median']:.3f} s from files (wall, median of "
        f"{report['repeats']}; CPU {mem['cpu_median']:.3f} s / {files['cpu_median']:.3f} s); peak traced {report['peak_traced_mib']:.0f} MiB, max RSS "
        f"{report['max_rss_mib']:.0f} MiB; load average before {report['loadavg_before'][0]:.2f} "
        f"on {report['affinity_cpus']} CPUs",
        file=sys.stderr,
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
