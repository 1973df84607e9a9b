"""The ``fusepose`` command line: one entry point with subcommands."""

from __future__ import annotations

import typer

app = typer.Typer(
    name="fusepose",
    help="IMU-vision sensor fusion in kinematic space for 3D human pose estimation (FusePose).",
    no_args_is_help=True,
    add_completion=False,
)


@app.command()
def demo() -> None:
    """Run the method end to end on the built-in synthetic capture studio."""
    from fusepose.demo import run_demo

    run_demo()


def main() -> None:
    """Console entry point."""
    app()
