"""``cod data``: generate synthetic datasets, look at a frame, count a dataset's labels."""

from __future__ import annotations

import os
import time
from pathlib import Path

import click

from cod_core.errors import CodInputError


def one_line(exc: Exception) -> str:
    """The message of ``exc`` as one line; an ``OSError`` names its file and the problem."""
    if isinstance(exc, OSError) and not isinstance(exc, CodInputError):
        where = exc.filename if exc.filename is not None else "(no file)"
        return f"{where}: {exc.strerror or type(exc).__name__}"
    return " ".join(str(exc).split("\n"))


def detect_format(root: Path) -> str:
    """``kitti`` or ``dair-v2x-i`` from a dataset root's layout; a folder inside a dataset root
    (``ROOT/training``, a ``velodyne`` folder) is an error that names the folder meant."""
    from cod_datasets.frame_lists import parent_hint

    if (root / "training").is_dir() or (root / "testing").is_dir():
        return "kitti"
    hint = parent_hint(root)
    if hint:
        raise CodInputError(hint, path=root)
    if (root / "data_info.json").is_file() or (root / "velodyne").is_dir():
        return "dair-v2x-i"
    raise CodInputError(
        "not a KITTI (training/, testing/) or DAIR-V2X-I (data_info.json, velodyne/) root",
        path=root,
    )


def open_dataset(root: Path, split: str, fmt: str, *, lidar_only: bool = False):
    """The adapter for ``root``; DAIR frames without an image are read LiDAR-only."""
    fmt = detect_format(root) if fmt == "auto" else fmt
    if fmt == "kitti":
        from cod_datasets.kitti import KittiDataset

        return KittiDataset(root, split, lidar_only=lidar_only)
    from cod_datasets.dair import DairV2XIDataset

    return DairV2XIDataset(root, split, lidar_only=lidar_only)


def _parse_split(text: str | None) -> dict[str, int] | None:
    """``--split train=80,val=20`` as ``{"train": 80, "val": 20}``; a usage error for a name
    that is not a plain word (``../x`` wrote outside ``--out``, ``=2`` a hidden
    ``ImageSets/.txt``) or given twice (the last count won silently)."""
    if not text:
        return None
    from cod_datasets.synthetic.settings import split_name_problem

    out: dict[str, int] = {}
    for item in text.split(","):
        name, sep, count = item.partition("=")
        if not sep or not count.strip().isdigit():
            raise click.BadParameter(
                f"expected NAME=COUNT[,NAME=COUNT...], got {item!r}", param_hint="--split"
            )
        name = name.strip()
        problem = split_name_problem(name)
        same = [n for n in out if n.lower() == name.lower()]
        if problem is None and same:  # also TRAIN beside train: one file where case is folded
            problem = f"split {name!r} is given twice" + (
                f" (as {same[0]!r})" if same[0] != name else ""
            )
        if problem:
            raise click.BadParameter(f"{problem} (in {item!r})", param_hint="--split")
        out[name] = int(count)
    return out


#: ``--format`` of the commands that read a root: its layout tells, unless named
ROOT_FORMAT = click.option(
    "--format",
    "fmt",
    type=click.Choice(["auto", "kitti", "dair-v2x-i"]),
    default="auto",
    show_default=True,
)


@click.group("data")
def data() -> None:
    """Datasets: generate synthetic data, show a frame, print label statistics, write a split."""


@data.command("synth")
@click.option(
    "--format",
    "fmt",
    type=click.Choice(["kitti", "dair-v2x-i"]),
    default="kitti",
    show_default=True,
)
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path), required=True)
@click.option(
    "--frames",
    type=click.IntRange(min=1),
    required=True,
    help="number of frames; without --split, 80 % go to train and the rest to val",
)
@click.option("--seed", type=int, default=0, show_default=True)
@click.option(
    "--split",
    "split_text",
    help="frames per split in id order, e.g. train=80,val=20 (default: 80/20 train/val)",
)
@click.option(
    "--png-level",
    type=click.IntRange(0, 9),
    default=0,
    show_default=True,
    help="zlib level of the KITTI PNGs: 0 stores them (1.4 MB, fastest), 1 about 0.8 MB",
)
@click.option(
    "--layout",
    type=click.Choice(["street", "parking"]),
    default="street",
    show_default=True,
    help="street scenes, or a car park with many unoccluded cars (quick overfitting checks)",
)
@click.option(
    "--image-scale",
    type=click.FloatRange(0.0, 1.0, min_open=True),
    default=None,
    help="DAIR-V2X-I only: render round(1080 s) x round(1920 s) images with the intrinsics "
    "scaled (0.5: 960x540, about 3x faster); default 1",
)
@click.option(
    "--force",
    is_flag=True,
    help="replace the dataset already in --out (its files are deleted first)",
)
def synth_command(
    fmt: str,
    out_dir: Path,
    frames: int,
    seed: int,
    split_text: str | None,
    png_level: int,
    layout: str,
    image_scale: float | None,
    force: bool,
) -> None:
    """Write a synthetic dataset in the real KITTI or DAIR-V2X-I file formats.

    --out must be empty or new; --force replaces a dataset there (never other files).
    """
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeRemainingColumn,
    )

    from cod_datasets.synthetic import write_synthetic_dataset

    split = _parse_split(split_text)
    extra = {} if image_scale is None else {"image_scale": image_scale}
    start = time.perf_counter()
    columns = (TextColumn("synth"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn())
    try:
        with Progress(*columns, transient=True) as bar:
            task = bar.add_task("synth", total=frames)
            write_synthetic_dataset(
                out_dir=out_dir,
                format=fmt,
                frames=frames,
                seed=seed,
                split=split,
                png_level=png_level,
                layout=layout,
                overwrite=force,
                on_frame=lambda done, _total: bar.update(task, completed=done),
                **extra,
            )
    except (ValueError, OSError) as exc:  # CodInputError is a ValueError
        raise click.ClickException(one_line(exc)) from None
    elapsed = time.perf_counter() - start
    click.echo(
        f"wrote {frames} {fmt} frames to {out_dir} in {elapsed:.1f} s ({frames / elapsed:.1f} frames/s)"
    )


@data.command("show")
@click.argument("root", type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option("--frame", "frame_id", required=True, help="frame id, e.g. 000003")
@click.option("--out", "out_path", type=click.Path(dir_okay=False, path_type=Path), required=True)
@click.option(
    "--split", default="all", show_default=True, help="split to look in (all: every frame)"
)
@ROOT_FORMAT
def show_command(root: Path, frame_id: str, out_path: Path, split: str, fmt: str) -> None:
    """Draw a frame: image with 2D and projected 3D boxes, and a bird's-eye view with the points.

    --frame takes the id as written (000003) or its number (3); --out ends in .png, .jpg or
    .jpeg, which decides the format.
    """
    from cod_datasets.show import picture_format, write_frame_view

    try:
        picture_format(out_path)  # an unknown extension fails before any work
        dataset, frame_id = _dataset_with_frame(root, split, fmt, frame_id)
        try:
            frame = dataset.prepare(dataset.load(frame_id))
        except CodInputError as exc:
            if "image file not found" not in str(exc):
                raise
            click.echo(f"note: {exc}; drawing the bird's-eye view only", err=True)
            dataset, frame_id = _dataset_with_frame(root, split, fmt, frame_id, lidar_only=True)
            frame = dataset.prepare(dataset.load(frame_id))
        write_frame_view(frame, out_path)
    except (CodInputError, OSError) as exc:
        raise click.ClickException(one_line(exc)) from None
    click.echo(f"wrote {out_path}")


def match_frame_id(wanted: str, ids: list[str]) -> str | None:
    """``wanted`` as it appears in ``ids``: the id itself, or the one id with that number
    (``3`` finds ``000003``); None when there is none or more than one."""
    if wanted in ids:
        return wanted
    if not wanted.strip().isdigit():
        return None
    number = int(wanted)
    matches = [i for i in ids if i.isdigit() and int(i) == number]
    return matches[0] if len(matches) == 1 else None


def _dataset_with_frame(
    root: Path, split: str, fmt: str, frame_id: str, *, lidar_only: bool = False
):
    """The dataset holding ``frame_id`` and the frame's id as the dataset spells it.

    For ``all`` a KITTI frame is looked up in every split list (a ``test`` one is read from
    ``testing/``), else among every frame of ``training/``, whatever the lists say: a frame in
    the folders is shown even when no list names it (before, it was looked for in ``train``
    alone, and a root without ``train.txt`` failed with "no split 'train'")."""
    from cod_datasets.fileio import read_id_list

    resolved = detect_format(root) if fmt == "auto" else fmt
    looked_in_lists = split == "all" and resolved == "kitti"
    if looked_in_lists:
        for name in ("trainval", "train", "val", "test"):
            listing = root / "ImageSets" / f"{name}.txt"
            if os.path.lexists(listing) and match_frame_id(frame_id, read_id_list(listing)):
                split = name
                break
    dataset = open_dataset(root, split, resolved, lidar_only=lidar_only)
    matched = match_frame_id(frame_id, dataset.frame_ids)
    if matched is None:
        where = (f"any split list (ImageSets/*.txt) or training/ ({len(dataset)} frames)"
                 if looked_in_lists else f"split {split!r} ({len(dataset)} frames)")  # fmt: skip
        raise CodInputError(f"no frame {frame_id!r} in {where}", path=root)
    return dataset, matched


@data.command("stats")
@click.argument("root", type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option("--split", default="all", show_default=True, help="a split name, or all frames")
@ROOT_FORMAT
def stats_command(root: Path, split: str, fmt: str) -> None:
    """Objects per class, per KITTI difficulty and per distance."""
    from rich.console import Console

    from cod_datasets.stats import collect_stats, stats_tables

    try:
        dataset = open_dataset(root, split, fmt, lidar_only=True)
        stats = collect_stats(dataset)
    except (CodInputError, OSError) as exc:
        raise click.ClickException(one_line(exc)) from None
    console = Console()
    for table in stats_tables(stats, f"{root} [{split}]"):
        console.print(table)


@data.command("split")
@click.argument("root", type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option(
    "--val-fraction",
    type=click.FloatRange(0.0, 1.0, min_open=True, max_open=True),
    default=0.5,
    show_default=True,
    help="share of the frames that go to val",
)
@click.option("--seed", type=int, default=0, show_default=True)
@ROOT_FORMAT
@click.option("--force", is_flag=True, help="replace ImageSets/train.txt and val.txt if there")
def split_command(root: Path, val_fraction: float, seed: int, fmt: str, force: bool) -> None:
    """Write ROOT/ImageSets/train.txt and val.txt: a seeded, disjoint split of every frame.

    A root without split lists puts every frame in every split; `cod run` refuses such a root
    (its validation frames would be its training frames). The split is random per frame: right
    for a set of independent frames (synthetic ones); frames of driving sequences (real KITTI)
    would leak near-duplicates across it, so use the standard lists there (3712 / 3769).
    """
    from cod_datasets.split_lists import write_split_lists

    try:
        fmt = detect_format(root) if fmt == "auto" else fmt
        if fmt == "dair-v2x-i" and os.path.lexists(root / "split_data.json"):
            raise CodInputError(
                "the DAIR-V2X-I reader takes its splits from this file, not from ImageSets",
                path=root / "split_data.json",
            )
        ids = open_dataset(root, "all", fmt, lidar_only=True).frame_ids
        written = write_split_lists(
            root, ids, val_fraction=val_fraction, seed=seed, overwrite=force
        )
    except (ValueError, OSError) as exc:  # CodInputError is a ValueError
        raise click.ClickException(one_line(exc)) from None
    for path in written.values():
        count = len(path.read_text(encoding="utf-8").split())
        click.echo(f"wrote {path} ({count} frames)")
