"""Typer command ``fuse`` (registered by :mod:`fusepose.cli` as ``fusepose fuse``)::

    fusepose fuse calib.toml pose/cam1_json pose/cam2_json ... --imu imu.csv \\
        --calibration imu_calib.toml --out results/ --method kinefuse --fps 60

Writes ``capture_fused.csv``, ``capture_triangulated.csv``, ``capture.npz``, ``capture.json`` and
``capture_fused.trc`` into the output folder and prints the diagnostics.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer


def fuse(
    rig: Annotated[Path, typer.Argument(help="camera calibration (.toml Pose2Sim/aniposelib, .cal)")],
    keypoints: Annotated[
        list[Path],
        typer.Argument(help="OpenPose JSON folders, one per camera in the rig's order (or one "
                            "folder holding one sub-folder per camera)"),
    ],
    out: Annotated[Path, typer.Option("--out", "-o", help="output folder")] = Path("fusepose_out"),
    imu: Annotated[Path | None, typer.Option("--imu", help="IMU orientation CSV")] = None,
    calibration: Annotated[
        Path | None, typer.Option("--calibration", help="IMU offsets (q_ref, q_bone), TOML/JSON")
    ] = None,
    skeleton: Annotated[str, typer.Option(help="totalcapture16 or human36m17")] = "totalcapture16",
    method: Annotated[str, typer.Option(help="kinefuse, naivefuse or none")] = "kinefuse",
    threshold: Annotated[float, typer.Option(help="screening angle, radians")] = 0.25,
    layout: Annotated[str, typer.Option(
        help="keypoint layout: body25b, body25, coco17, or the names in order, comma-separated")
    ] = "body25b",
    fps: Annotated[float, typer.Option(help="camera frame rate (frame n at n / fps s)")] = 30.0,
    imu_time_offset: Annotated[float, typer.Option(help="IMU clock minus camera clock, s")] = 0.0,
    robust: Annotated[bool, typer.Option(help="robust triangulation")] = True,
) -> None:
    """Fuse a capture: 2D detections + camera rig (+ IMU files) -> 3D poses and exports."""
    from fusepose.capture.pipeline import fuse_capture

    if method != "none" and (imu is None or calibration is None):
        raise typer.BadParameter(f"--method {method} needs --imu and --calibration "
                                 "(or use --method none)")
    try:
        result = fuse_capture(rig, keypoints, imu, calibration, skeleton=skeleton, method=method,
                              threshold=threshold, robust=robust, layout=layout, fps=fps,
                              imu_time_offset=imu_time_offset)
    except ValueError as e:
        typer.echo(f"error: {e}", err=True)
        raise typer.Exit(code=1) from None
    written = result.save(out, fps=fps)
    summary = {k: v for k, v in result.diagnostics.items() if k != "frames_without_detection"}
    typer.echo(json.dumps(summary, indent=1))
    for kind, path in written.items():
        typer.echo(f"{kind}: {path}")
