"""``cod predict``: a checkpoint's detections on a split, written as the result layout."""

from __future__ import annotations

import sys
from pathlib import Path

import click

from cod_core.cli.engine_errors import fail, input_errors

EXAMPLES = """
\b
Examples:
  cod predict --checkpoint runs/pp/checkpoints/best.pt --out results/cod
  cod predict --checkpoint runs/pp/checkpoints/best.pt --method projection \\
      --calib-noise-preset paper --out results/projection-paper
  cod predict --checkpoint runs/second/checkpoints/last.pt --method matching \\
      --image-checkpoint runs/rtdetr/checkpoints/last.pt --out results/matching
  cod predict --checkpoint CKPT --dataset kitti --data-root /path/to/KITTI --split val \\
      --calib-noise rot=0.02,trans=0.1 --seed 1 --out results/noisy
  cod-eval kitti results/cod/label_2 results/cod      # then evaluate

\b
Writes OUT/data/<id>.txt (KITTI results, 16 columns, line i = object i), OUT/image_only/,
OUT/label_2/ (ground truth of the frames) and OUT/meta.json; nothing is left half-written.
"""


@click.command("predict", epilog=EXAMPLES,
               context_settings={"help_option_names": ["-h", "--help"]})  # fmt: skip
@click.option("--checkpoint", type=click.Path(path_type=Path), required=True,
              help="A checkpoint of cod train (cod, lidar or image).")  # fmt: skip
@click.option("--method", default="cod", show_default=True,
              help="cod | projection | matching.")  # fmt: skip
@click.option("--image-checkpoint", type=click.Path(path_type=Path), default=None,
              help="RT-DETR checkpoint (cod train --image-only) for --method matching.")  # fmt: skip
@click.option("--dataset", default=None, help="Registered dataset (default: the checkpoint's).")
@click.option("--data-root", type=click.Path(path_type=Path), default=None,
              help="Dataset root (default: the checkpoint's).")  # fmt: skip
@click.option("--split", default="val", show_default=True, help="Split to predict.")
@click.option("--calib-noise", default=None, metavar="rot=RAD,trans=M",
              help="Calibration noise std per axis (radians, metres).")  # fmt: skip
@click.option("--calib-noise-preset", type=click.Choice(["none", "paper", "rot", "trans"]),
              default=None, help="paper: 0.01 rad and 0.045 m per axis; rot/trans: one of them.")  # fmt: skip
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the noise draws.")
@click.option("--batch-size", type=click.IntRange(min=1), default=None, help="Frames per batch.")
@click.option("--workers", type=click.IntRange(min=0), default=None, help="DataLoader workers.")
@click.option("--out", type=click.Path(path_type=Path), required=True, help="Result folder.")
@click.option("--device", type=click.Choice(["auto", "cpu", "cuda"]), default=None,
              help="Where the models run (default auto: the first CUDA GPU when there is one, "
                   "else the CPU).")  # fmt: skip
@click.option("--no-progress", is_flag=True, help="No progress bar.")
def predict_command(checkpoint, method, image_checkpoint, dataset, data_root, split, calib_noise,
                    calib_noise_preset, seed, batch_size, workers, out, device,
                    no_progress) -> None:  # fmt: skip
    """Run a checkpoint on a split and write KITTI result files for cod-eval."""
    if calib_noise and calib_noise_preset:
        fail("give --calib-noise or --calib-noise-preset, not both")
    if image_checkpoint and method != "matching":  # before, it was read for nothing
        fail(f"--image-checkpoint is for --method matching only (the {method} method has no use "
             "for a separate image detector)")  # fmt: skip
    from cod_core.engine import predict

    try:
        with input_errors():
            written = predict(
                checkpoint=checkpoint,
                out_dir=out,
                method=method,
                split=split,
                data_root=data_root,
                dataset=dataset,
                image_checkpoint=image_checkpoint,
                calib_noise=calib_noise or calib_noise_preset,
                seed=seed,
                progress=not no_progress,
                batch_size=batch_size,
                num_workers=workers,
                device=device,
            )
    except KeyboardInterrupt:  # the staging folder is removed; earlier results stay
        from cod_core.engine.publish import JOURNAL

        if (out / JOURNAL).exists():  # stopped between the renames of its publish
            click.echo(f"interrupted while the results moved into {out}; the next cod predict "
                       "into it finishes that move first", err=True)  # fmt: skip
        else:
            click.echo(f"interrupted; nothing written to {out}", err=True)
        sys.exit(130)
    click.echo(f"wrote {written}/data ({method}); evaluate: {_eval_command(Path(written))}")


def _eval_command(written: Path) -> str:
    """The cod-eval command that scores ``written``: with ``--classes`` the model's classes
    when they are not cod-eval's default three (its mAP averages the classes it is given, so a
    Car-only model's would be divided by 3)."""
    import json
    import shlex

    from cod_eval.kitti_classes import DEFAULT_CLASSES, SUPPORTED_CLASSES

    if not (written / "label_2").is_dir():
        return "nothing to score: the split has no labels"
    folder = shlex.quote(str(written))
    command = f"cod-eval kitti {shlex.quote(str(written / 'label_2'))} {folder}"
    try:
        names = json.loads((written / "meta.json").read_text(encoding="utf-8"))["class_names"]
    except (OSError, ValueError, KeyError):
        return command
    known = {c.lower(): c for c in SUPPORTED_CLASSES}
    classes = [known[n.lower()] for n in names if n.lower() in known]
    if classes and tuple(classes) != DEFAULT_CLASSES:
        command += f" --classes {','.join(classes)}"
    return command
