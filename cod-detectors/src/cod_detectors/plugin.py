"""The built-in detectors' plugin, registered through the ``cod`` entry point like any third party."""

from __future__ import annotations

from collections.abc import Callable
from importlib import import_module

from cod_core.plugins.specs import DetectorSpec

#: Model modules; each defines ``detector_spec() -> DetectorSpec``.
DETECTOR_MODULES = (
    "cod_detectors.models.pointpillars",
    "cod_detectors.models.second",
    "cod_detectors.models.pillarnet",
    "cod_detectors.models.centerpoint",
)


def cod_register_detectors(register: Callable[[DetectorSpec], None]) -> None:
    """Register PointPillars, SECOND, PillarNet and CenterPoint."""
    for module in DETECTOR_MODULES:
        register(import_module(module).detector_spec())


def cod_register_commands(cli) -> None:
    """Add ``cod bench detectors`` (latency of every detector and preset on a KITTI-size cloud)."""
    import click

    bench = cli.commands.get("bench")
    if bench is None:
        return

    @bench.command("detectors")
    @click.option(
        "--quick",
        is_flag=True,
        help="Only the tiny presets, 3 runs each (default: every preset, 5 runs).",
    )
    def bench_detectors(quick: bool) -> None:
        """Latency of every registered detector and preset on a ~120,000-point cloud (CPU)."""
        from cod_core.cli.bench import run_and_print
        from cod_detectors.benchmark import run_benchmark

        columns = ["detector", "preset", "voxelize_ms", "forward_ms", "runs", "parameters", "error"]
        run_and_print(
            lambda progress: run_benchmark(quick=quick, progress=progress),
            title=lambda rows: (
                f"3D detectors on CPU (median ms), {rows[0]['cloud'] if rows else ''}"
            ),
            columns=columns,
        )
