"""``cod train``: train a COD model (or a bare 3D detector / RT-DETR) from a run config."""

from __future__ import annotations

import os
import shlex
import subprocess
import sys
from pathlib import Path

import click

from cod_core.cli.engine_errors import fail, input_errors

EXAMPLES = """
\b
Examples:
  cod train --detector pointpillars --dataset synthetic --data-root data/synth --out runs/pp
  cod train --detector second --lidar-only --epochs 5 --data-root data/synth --out runs/second
  cod train --image-only --data-root data/synth --out runs/rtdetr
  cod train --config my_run.toml --set optimization.lr=2e-4 --out runs/lr2e-4
  cod train --out runs/pp --resume                     # continue after Ctrl-C
  cod train --preset kitti --dataset kitti --data-root /path/to/KITTI --out runs/cod \
      --init image=rtdetr_r18vd_dec3_6x_coco_from_paddle.pth --init lidar=pointpillar_7728.pth
  cod train --preset kitti --dataset kitti --data-root /path/to/KITTI --devices 8 --out runs/k

\b
A run config is TOML (see `--print-config`); `--set key=value` overrides any key, an
unknown key is an error. Ctrl-C / SIGTERM saves a checkpoint; `--resume` continues from it.
"""


def _overrides(**options: object) -> list[str]:
    from cod_core.engine.config import override_text

    sets: list[str] = []

    def put(key: str, value: object) -> None:  # a path as it is: quotes, backslashes and all
        sets.append(override_text(key, value if isinstance(value, int | float) else str(value)))

    mapping = {
        "detector": "model.detector",
        "dataset": "data.dataset",
        "data_root": "data.root",
        "epochs": "optimization.epochs",
        "max_steps": "optimization.max_steps",
        "batch_size": "optimization.batch_size",
        "calib_noise": "data.calibration_noise",
        "seed": "seed",
        "workers": "runtime.num_workers",
        "devices": "runtime.devices",
    }
    for name, key in mapping.items():
        if options.get(name) is not None:
            put(key, options[name])
    if options.get("init"):
        sets.append(override_text("model.init", list(options["init"])))
    if options.get("image_only"):
        put("model.kind", "image")
    if options.get("lidar_only"):
        put("model.kind", "lidar")
    return sets


def _launch_distributed(devices: int, argv: list[str]) -> int:
    """Run this command again under torchrun with ``devices`` processes."""
    command = [sys.executable, "-m", "cod_core.engine.launch", "--standalone",
               f"--nproc-per-node={devices}", "-m", "cod_core.engine.train", *argv,
               "--set", f"runtime.devices={devices}"]  # fmt: skip
    return subprocess.call(command)


def _forwarded_argv() -> list[str]:
    """This command's own arguments (after ``cod train`` or ``python -m cod_core.engine.train``)."""
    return sys.argv[2:] if sys.argv[1:2] == ["train"] else sys.argv[1:]


def _strip_devices(argv: list[str]) -> list[str]:
    out, skip = [], False
    for arg in argv:
        if skip:
            skip = False
            continue
        if arg == "--devices":
            skip = True
            continue
        if arg.startswith("--devices="):
            continue
        out.append(arg)
    return out


def _check_epochs(options: dict, config: dict) -> None:
    """``--epochs`` where the config's max_steps ends the run: an error, not an ignored option."""
    max_steps = config["optimization"]["max_steps"]
    if options["epochs"] is not None and options["max_steps"] is None and max_steps > 0:
        fail(f"--epochs {options['epochs']} would not be used: optimization.max_steps = "
             f"{max_steps} stops the run first; add --max-steps 0 to train by epochs")  # fmt: skip


@click.command("train", epilog=EXAMPLES, context_settings={"help_option_names": ["-h", "--help"]})
@click.option(
    "--config", "config_file", default=None, help="Run config: a TOML file, or tiny/kitti."
)
@click.option("--preset", type=click.Choice(["tiny", "kitti"]), default=None,
              help="Built-in run config (model preset, optimization); default tiny.")  # fmt: skip
@click.option("--detector", default=None, help="Registered 3D detector (`cod detectors`).")
@click.option("--dataset", default=None, help="Registered dataset (`cod datasets`).")
@click.option("--data-root", type=click.Path(path_type=Path), default=None, help="Dataset root.")
@click.option("--epochs", type=click.IntRange(min=1), default=None, help="Training epochs.")
@click.option("--max-steps", type=click.IntRange(min=0), default=None,
              help="Stop after N steps (0: train --epochs).")  # fmt: skip
@click.option("--batch-size", type=click.IntRange(min=1), default=None, help="Frames per step.")
@click.option("--workers", type=click.IntRange(min=0), default=None, help="DataLoader workers.")
@click.option("--seed", type=int, default=None, help="Run seed.")
@click.option("--image-only", is_flag=True, help="Train a bare RT-DETR (model.kind=image).")
@click.option("--lidar-only", is_flag=True, help="Train a bare 3D detector (model.kind=lidar).")
@click.option("--calib-noise", default=None,
              help="Training calibration noise: none|paper|rot|trans or rot=RAD,trans=M.")  # fmt: skip
@click.option("--init", multiple=True, metavar="ROLE=PATH",
              help="Upstream weights first: image=RTDETR.pth, lidar=OPENPCDET.pth "
                   "(lidar:spconv1=PATH for spconv 1.x checkpoints).")  # fmt: skip
@click.option("--set", "sets", multiple=True, metavar="KEY=VALUE", help="Override a config key.")
@click.option("--out", type=click.Path(path_type=Path), default=Path("runs/train"),
              show_default=True, help="Run folder (checkpoints/, log.jsonl, config.toml).")  # fmt: skip
@click.option("--resume", is_flag=True, help="Continue from OUT/checkpoints/last.pt.")
@click.option("--devices", type=click.IntRange(min=1), default=None,
              help="Processes (GPUs, or CPU processes with gloo) via torchrun; default the "
                   "config's runtime.devices (1).")  # fmt: skip
@click.option("--print-config", is_flag=True, help="Print the resolved config and exit.")
@click.option("--no-progress", is_flag=True, help="No progress bar.")
def train_command(config_file, preset, sets, out, resume, print_config, no_progress,
                  **options) -> None:  # fmt: skip
    """Train a model from a run config; checkpoints are saved atomically every epoch."""
    if options["image_only"] and options["lidar_only"]:
        fail("--image-only and --lidar-only exclude each other")
    if config_file and preset:
        fail("give --config or --preset, not both (a config file names its base)")
    from cod_core.engine import dump_toml, load_run_config

    base = config_file or preset or "tiny"
    saved = out / "config.toml"
    if resume and not (config_file or preset) and saved.is_file():
        base = saved  # the run's own resolved config; options given here still override it
    with input_errors():
        config = load_run_config(base,
                                 overrides=[*_overrides(**options), *sets])  # fmt: skip
    _check_epochs(options, config)
    if print_config:
        click.echo(dump_toml(config), nl=False)
        return
    devices = config["runtime"]["devices"]  # --devices, else the config's
    if devices > 1 and "WORLD_SIZE" not in os.environ:
        sys.exit(_launch_distributed(devices, _strip_devices(_forwarded_argv())))
    from cod_core.engine import train

    try:
        with input_errors():
            result = train(config, out_dir=out, resume=resume, progress=not no_progress)
    except KeyboardInterrupt:  # a second Ctrl-C: stop at once, the last checkpoint stays
        click.echo(f"aborted; the last checkpoint in {out}/checkpoints is kept", err=True)
        sys.exit(130)
    if int(os.environ.get("RANK", "0")) != 0:
        return
    if result.interrupted:
        click.echo(f"stopped at step {result.steps}; checkpoint {result.last_checkpoint} "
                   f"(continue with: cod train --out {shlex.quote(str(out))} --resume)",
                   err=True)  # fmt: skip
        sys.exit(130)
    steps = f"{result.steps} step{'' if result.steps == 1 else 's'}"
    click.echo(f"trained {steps}; last checkpoint {result.last_checkpoint}")
    if result.best_checkpoint is not None and result.history:
        click.echo(f"best checkpoint {result.best_checkpoint}")
