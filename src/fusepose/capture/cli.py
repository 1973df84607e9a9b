"""Typer command ``fuse`` (registered by :mod:`fusepose.cli` as ``fusepose fuse``)::

    fusepose fuse calib.toml pose/cam1_json pose/cam2_json ... --imu imu.csv \\
        --imu-calibration imu_calib.toml --out results/ --method kinefuse --fps 60

``--imu-calibration auto`` and ``--imu-time-offset auto`` find the IMU offsets and the clock offset
from the capture itself (:mod:`fusepose.capture.imu_step`); the offsets found are written as
``capture_imu_calibration.toml`` for reuse.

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
    imu: Annotated[Path | None, typer.Option(
        "--imu", help="IMU orientation CSV, or a folder of Xsens MT Manager exports (--imu-map)")
    ] = None,
    calibration: Annotated[str | None, typer.Option(
        "--imu-calibration", "--calibration",
        help="IMU offsets (q_ref, q_bone) TOML/JSON, or 'auto': found from the capture")
    ] = None,
    skeleton: Annotated[str, typer.Option(help="totalcapture16 or human36m17")] = "totalcapture16",
    method: Annotated[str, typer.Option(help="kinefuse, naivefuse or none")] = "kinefuse",
    threshold: Annotated[float, typer.Option(help="screening angle, radians")] = 0.25,
    layout: Annotated[str, typer.Option(
        help="keypoint layout: body25b, body25, coco17, or the names in order, comma-separated")
    ] = "body25b",
    fps: Annotated[float, typer.Option(help="camera frame rate (frame n at n / fps s)")] = 30.0,
    imu_time_offset: Annotated[str, typer.Option(
        help="IMU clock minus camera clock, s, or 'auto': found from the motion")] = "0",
    quat_order: Annotated[str, typer.Option(help="the IMU CSV's quaternion order: xyzw or wxyz")
                          ] = "xyzw",
    imu_map: Annotated[Path | None, typer.Option(
        help="sensor_id,bone map of a folder of Xsens exports")] = None,
    imu_drift_window: Annotated[float | None, typer.Option(
        help="with --imu-calibration auto: re-estimate each heading over windows of this many s")
    ] = None,
    robust: Annotated[bool, typer.Option(help="robust triangulation")] = True,
) -> None:
    """Fuse a capture: 2D detections + camera rig (+ IMU files) -> 3D poses and exports."""
    from fusepose.capture.pipeline import fuse_capture

    if method != "none" and (imu is None or calibration is None):
        raise typer.BadParameter(f"--method {method} needs --imu and --imu-calibration "
                                 "(a file or 'auto'; or use --method none)")
    offset = _seconds_or_auto(imu_time_offset)
    try:
        result = fuse_capture(rig, keypoints, imu, calibration, skeleton=skeleton, method=method,
                              threshold=threshold, robust=robust, layout=layout, fps=fps,
                              imu_time_offset=offset, quat_order=quat_order, imu_map=imu_map,
                              auto_window_s=imu_drift_window)
    except ValueError as e:
        typer.echo(f"error: {e}", err=True)
        raise typer.Exit(code=1) from None
    written = result.save(out, fps=fps)
    summary = {k: v for k, v in result.diagnostics.items()
               if k not in ("frames_without_detection", "imu_calibration")}
    typer.echo(json.dumps(summary, indent=1))
    for line in _imu_lines(result.diagnostics):
        typer.echo(line)
    for kind, path in written.items():
        typer.echo(f"{kind}: {path}")


def _seconds_or_auto(value: str) -> float | str:
    """``--imu-time-offset``: seconds or ``auto``."""
    if value.strip().lower() == "auto":
        return "auto"
    try:
        return float(value)
    except ValueError:
        raise typer.BadParameter(f"--imu-time-offset must be seconds or 'auto', got {value!r}"
                                 ) from None


def _imu_lines(diagnostics: dict) -> list[str]:
    """The IMU step on the console: the clock offset and each sensor's calibration fit."""
    lines = []
    if diagnostics.get("imu_time_offset_source") == "auto":
        lines.append(f"IMU time offset (auto): {diagnostics['imu_time_offset_s']:+.4f} s, speed "
                     f"correlation {diagnostics['imu_time_offset_correlation']:.2f}, clock rate "
                     f"{diagnostics['imu_clock_rate_ppm']:+.0f} ppm")
    if diagnostics.get("imu_calibration_source") == "auto":
        for bone, c in diagnostics["imu_calibration"].items():
            drift = c.get("heading_drift_range_deg")
            lines.append(f"IMU calibration (auto) {bone}: residual {c['residual_deg']:.1f} deg, "
                         f"{c['frames_used']} frames, twist from {c['twist']}"
                         + ("" if drift is None else f", heading drift {drift:.1f} deg"))
    return lines
