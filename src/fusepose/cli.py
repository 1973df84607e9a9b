"""The ``fusepose`` command line: one entry point with subcommands."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

app = typer.Typer(
    name="fusepose",
    help="IMU-vision sensor fusion in kinematic space for 3D human pose estimation (FusePose).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_show_locals=False,
)


@app.callback()
def _root() -> None:
    """IMU-vision sensor fusion in kinematic space for 3D human pose estimation (FusePose)."""


@app.command()
def demo(
    quick: Annotated[bool, typer.Option("--quick", help="A small studio: under a minute.")] = False,
    seed: Annotated[int, typer.Option(help="Seed of everything (reproducible runs).")] = 0,
    bvh: Annotated[
        list[Path] | None,
        typer.Option(help="Real mocap clips (BVH) instead of procedural motion: --bvh A.bvh B.bvh ... (or the option repeated).", exists=True, dir_okay=False),
    ] = None,
    more_bvh: Annotated[
        list[Path] | None,
        typer.Argument(help="More BVH clips after --bvh (a shell glob: --bvh clips/*.bvh).", exists=True, dir_okay=False, show_default=False),
    ] = None,
    out: Annotated[Path, typer.Option(help="Report folder (tables, metrics.json, plots).")] = Path("fusepose-report"),
    threshold: Annotated[float, typer.Option(help="Screening angle of NaiveFuse/KineFuse, radians.")] = 0.25,
    known_lengths: Annotated[bool, typer.Option("--known-lengths", help="Give the fusions the true bone lengths (the paper) instead of estimating them from the capture.")] = False,
    no_adadeepfuse: Annotated[bool, typer.Option("--no-adadeepfuse", help="Skip training AdaDeepFuse.")] = False,
    bvh_height_mm: Annotated[float | None, typer.Option(help="Rescale every BVH clip to this standing height (mm) instead of trusting the file's units.")] = None,
    bvh_headings: Annotated[int, typer.Option(min=1, help="Film each BVH clip at this many headings over a quarter turn (1: the file's own heading).")] = 4,
) -> None:
    """Run the paper's experiment end to end on the built-in synthetic capture studio."""
    from fusepose.demo import DemoOptions, run_demo

    if more_bvh and not bvh:
        raise typer.BadParameter(
            f"{more_bvh[0]}: BVH files go after --bvh (fusepose demo --bvh A.bvh B.bvh)",
            param_hint="BVH files",
        )
    run_demo(
        DemoOptions(
            quick=quick, seed=seed, bvh=(*(bvh or ()), *(more_bvh or ())), out=out, threshold=threshold,
            lengths="known" if known_lengths else "estimated", adadeepfuse=not no_adadeepfuse,
            bvh_height_mm=bvh_height_mm, bvh_headings=bvh_headings,
        )
    )


def _register() -> None:
    """Subcommands whose options live with their packages."""
    from fusepose.capture.cli import fuse
    from fusepose.engine.cli import evaluate, presets, train

    app.command("train")(train)
    app.command("eval")(evaluate)
    app.command("presets")(presets)
    app.command("fuse")(fuse)


_register()


def main() -> None:
    """Console entry point."""
    app()
