"""Where a ``cod run`` training step spends its time: cProfile over a few steps of the engine's
own loop (the loader in the main process, one thread, as ``cod run`` trains on a 2-core CPU).

    python benchmarks/profile_train_step.py --root DATA [--kind cod|lidar|image]
        [--detector pillarnet] [--steps 30] [--top 25]
        [--no-profile] [--set KEY=VALUE ...]

DATA is a synthetic KITTI-format folder (``cod data synth``, or one ``cod run`` cached).
Prints the seconds per step and the functions with the most cumulative and own time.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import tempfile
import time


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--root", required=True)
    parser.add_argument("--kind", default="cod", choices=("cod", "lidar", "image"))
    parser.add_argument("--detector", default="pillarnet")
    parser.add_argument("--steps", type=int, default=30)
    parser.add_argument("--top", type=int, default=25)
    parser.add_argument("--no-profile", action="store_true", help="only time the steps")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="a run-config override, e.g. data.class_balanced=true")  # fmt: skip
    args = parser.parse_args()

    from pathlib import Path

    from cod_core.engine import load_run_config, train
    from cod_core.engine.threads import set_thread_pools

    set_thread_pools(1)
    overrides = [
        f'model.kind="{args.kind}"',
        f'model.detector="{args.detector}"',
        'model.class_names=["Car", "Pedestrian", "Cyclist"]',
        'data.dataset="kitti"',
        f'data.root="{args.root}"',
        'data.val_split="train"',
        'data.calibration_noise="paper"' if args.kind == "cod" else 'data.calibration_noise="none"',
        f"optimization.max_steps={args.steps}",
        "eval.every_epochs=0",
        "eval.max_frames=1",
        "eval.precise_bn_frames=0",
        "runtime.threads=1",
        "runtime.num_workers=0",
        "data.cache_frames=true",  # as cod run trains
        *args.set,
    ]
    config = load_run_config("tiny", overrides=overrides)
    import statistics

    from cod_core.engine import trainer

    step_seconds: list[float] = []
    plain_step = trainer._Run.train_step

    def timed_step(run, batch):
        tick = time.perf_counter()
        result = plain_step(run, batch)
        step_seconds.append(time.perf_counter() - tick)
        return result

    trainer._Run.train_step = timed_step
    with tempfile.TemporaryDirectory() as out:
        profile = cProfile.Profile()
        start = time.perf_counter()
        if not args.no_profile:
            profile.enable()
        train(config, out_dir=Path(out), progress=False)
        profile.disable()
        seconds = time.perf_counter() - start
    print(f"{args.kind} {args.detector}: "
          f"{seconds / args.steps:.3f} s per step "
          f"({args.steps} steps, start-up and end-of-training check included); "
          f"median forward+backward+update {statistics.median(step_seconds[2:]):.3f} s")  # fmt: skip
    if args.no_profile:
        return
    stats = pstats.Stats(profile)
    stats.sort_stats("cumulative").print_stats(args.top)
    stats.sort_stats("tottime").print_stats(args.top)


if __name__ == "__main__":
    main()
