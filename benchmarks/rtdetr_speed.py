"""RT-DETR CPU speed: R18 latency at 640×192 and 640×640 (batch 1), tiny training step.

Usage: ``.venv/bin/python benchmarks/rtdetr_speed.py [--quick] [--threads N] [--json PATH]``
(the same figures as ``cod bench rtdetr``, via :func:`cod_core.rtdetr.benchmark.run_benchmark`).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
from pathlib import Path

import torch

from cod_core.rtdetr.benchmark import run_benchmark


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repetitions, no fused variants")
    parser.add_argument("--threads", type=int, default=None, help="torch intra-op threads")
    parser.add_argument("--json", type=Path, default=None, help="also write the records here")
    args = parser.parse_args()
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    records = run_benchmark(quick=args.quick)
    print(
        f"torch {torch.__version__}, {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs"
    )
    for r in records:
        print(
            f"{r['name']:<40} batch {r['batch']}  median {r['median_ms']:>8.1f} ms  "
            f"(min {r['min_ms']:.1f}, {r['runs']} runs, {r['threads']} threads)"
        )
    if args.json is not None:
        fd, tmp = tempfile.mkstemp(dir=args.json.parent, suffix=".tmp")
        with os.fdopen(fd, "w") as f:
            json.dump(records, f, indent=2)
        os.replace(tmp, args.json)


if __name__ == "__main__":
    main()
