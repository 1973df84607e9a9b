"""Typer command ``fuse`` (registered by :mod:`fusepose.cli` as ``fusepose fuse``)::

    fusepose fuse calib.toml pose/cam1_json pose/cam2_json ... --imu imu.csv \\
        --calibration imu_calib.toml --out results/ --method kinefuse --fps 60

Writes ``capture_fused.csv``, ``capture_triangulated.csv``, ``capture.npz``, ``capture.json``,
``capture_fused.trc``, ``capture_angles.mot``, ``capture_fused.bvh`` and ``capture_viewer.html``
into the output folder (docs/capture-formats.md) and prints the diagnostics.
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
                            "folder holding one sub-folder per camera); MMPose JSON files or "
                            "folders, DeepLabCut CSV files"),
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
    person: Annotated[str | None, typer.Option(
        help="several people: associate them across views and over time, fuse person N (0: the "
             "one seen longest) or 'all' (each into OUT/person_N)")] = None,
    input_format: Annotated[str, typer.Option(
        "--format", help="detections: auto, openpose, mmpose or deeplabcut (layout: the file's "
                         "own unless --layout is given)")] = "auto",
    trc_markers: Annotated[str, typer.Option(
        help="TRC marker names: joints (the skeleton's) or pose2sim (Pose2Sim's marker set)")
    ] = "joints",
    bvh_unit: Annotated[str, typer.Option(help="BVH length unit: cm, m or mm")] = "cm",
) -> None:
    """Fuse a capture: 2D detections + camera rig (+ IMU files) -> 3D poses and exports."""
    from fusepose.capture.pipeline import fuse_capture
    from fusepose.capture.sources import detect_format, fuse_people

    if method != "none" and (imu is None or calibration is None):
        raise typer.BadParameter(f"--method {method} needs --imu and --calibration "
                                 "(or use --method none)")
    if trc_markers not in ("joints", "pose2sim"):
        raise typer.BadParameter(f"--trc-markers must be joints or pose2sim, got {trc_markers!r}")
    if bvh_unit not in ("cm", "m", "mm"):
        raise typer.BadParameter(f"--bvh-unit must be cm, m or mm, got {bvh_unit!r}")
    saving = {"fps": fps, "trc_markers": None if trc_markers == "joints" else trc_markers,
              "bvh_unit": bvh_unit}
    try:
        if person is not None or input_format != "auto" or detect_format(keypoints[0]) != "openpose":
            results = fuse_people(
                rig, keypoints, person if person is not None else 0, input_format=input_format,
                layout=layout if layout != "body25b" or input_format == "openpose" else "auto",
                imu_csv=imu, calibration=calibration, skeleton=skeleton, method=method,
                threshold=threshold, robust=robust, fps=fps, imu_time_offset=imu_time_offset)
            if person == "all":
                for n, r in results.items():
                    typer.echo(f"person {n}: {r.save(out / f'person_{n}', **saving)['npz']}")
                return
            result = next(iter(results.values()))
        else:
            result = fuse_capture(rig, keypoints, imu, calibration, skeleton=skeleton,
                                  method=method, threshold=threshold, robust=robust,
                                  layout=layout, fps=fps, imu_time_offset=imu_time_offset)
        written = result.save(out, **saving)
    except ValueError as e:
        typer.echo(f"error: {e}", err=True)
        raise typer.Exit(code=1) from None
    summary = {k: v for k, v in result.diagnostics.items() if k != "frames_without_detection"}
    typer.echo(json.dumps(summary, indent=1))
    for kind, path in written.items():
        typer.echo(f"{kind}: {path}")
