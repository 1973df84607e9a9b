"""Typer command ``fuse`` (registered by :mod:`fusepose.cli` as ``fusepose fuse``)::

    fusepose fuse calib.toml pose/cam1_json pose/cam2_json ... --imu imu.csv \\
        --imu-calibration imu_calib.toml --out results/ --method kinefuse --fps 60

``--imu-calibration auto`` and ``--imu-time-offset auto`` find the IMU offsets and the clock offset
from the capture itself (:mod:`fusepose.capture.imu_step`); the offsets found are written as
``capture_imu_calibration.toml`` for reuse.

Every option can come from a ``fuse.toml`` (``--config``, :mod:`fusepose.capture.config`); the
flags given override it. Writes ``capture_fused.csv``, ``capture_triangulated.csv``,
``capture.npz``, ``capture.json``, ``capture_fused.trc``, ``capture_angles.mot``,
``capture_fused.bvh``, ``capture_viewer.html`` (docs/capture-formats.md) and the resolved
``fuse.toml`` into the output folder (one set, replacing the previous one; a non-empty folder
fusepose did not write needs ``--overwrite``) and prints the diagnostics. Warnings print as one
``warning: ...`` line each; a user error (a bad file or option) is one line, ``error: ...``
naming the file, with exit code 2.
"""

from __future__ import annotations

import json
import math
import warnings
from pathlib import Path
from typing import Annotated, Any

import typer


def fuse(
    rig: Annotated[
        Path | None,
        typer.Argument(
            help="camera calibration (.toml Pose2Sim/aniposelib/Caliscope, .cal, a Qualisys "
            ".qca.txt, a Vicon .xcp, or EasyMocap's intri.yml/extri.yml folder); or, alone, a "
            "Pose2Sim, EasyMocap or FreeMoCap recording folder"
        ),
    ] = None,
    keypoints: Annotated[
        list[Path] | None,
        typer.Argument(
            help="OpenPose JSON folders, one per camera in the rig's order (or one "
            "folder holding one sub-folder per camera); MMPose JSON files or "
            "folders, AlphaPose results files, EasyMocap annots folders, DeepLabCut CSV files; "
            "or one FreeMoCap 2D .npy of every camera; YOLO labels folders"
        ),
    ] = None,
    config: Annotated[
        Path | None, typer.Option("--config", help="fuse.toml holding any of these options")
    ] = None,
    out: Annotated[Path | None, typer.Option("--out", "-o", help="output folder")] = None,
    imu: Annotated[
        Path | None,
        typer.Option(
            "--imu",
            help="IMU orientation CSV, an OpenSense orientations .sto, an Xsens MVN .mvnx, an "
            "APDM Opal .h5 recording, a BIDS motion recording's _motion.tsv, or a folder of "
            "Xsens MT Manager or Movella DOT exports or x-io recordings (--imu-map)",
        ),
    ] = None,
    calibration: Annotated[
        str | None,
        typer.Option(
            "--imu-calibration",
            "--calibration",
            help="IMU offsets (q_ref, q_bone) TOML/JSON, or 'auto': found from the capture",
        ),
    ] = None,
    skeleton: Annotated[str | None, typer.Option(help="totalcapture16 or human36m17")] = None,
    method: Annotated[
        str | None, typer.Option(help="kinefuse, naivefuse, adadeepfuse (shipped weights) or none")
    ] = None,
    threshold: Annotated[float | None, typer.Option(help="screening angle, radians")] = None,
    layout: Annotated[
        str | None,
        typer.Option(
            help="keypoint layout: auto (by the keypoint count; the default), body25b, body25, "
            "coco18, mpi15, coco17, halpe26, wholebody, or the names in order, comma-separated"
        ),
    ] = None,
    fps: Annotated[
        float | None, typer.Option(help="camera frame rate, required (frame n at n / fps s)")
    ] = None,
    imu_time_offset: Annotated[
        str | None,
        typer.Option(help="IMU clock minus camera clock, s, or 'auto': found from the motion"),
    ] = None,
    quat_order: Annotated[
        str | None, typer.Option(help="the IMU CSV's quaternion order: xyzw or wxyz")
    ] = None,
    imu_map: Annotated[
        Path | None,
        typer.Option(
            help="sensor_id,bone map of a folder of Xsens exports or x-io recordings, an APDM "
            ".h5 or a BIDS motion recording (its tracked points)"
        ),
    ] = None,
    imu_ahrs: Annotated[
        bool | None,
        typer.Option(
            help="orientations from the raw gyroscope/accelerometer/magnetometer samples "
            "(x-io's Fusion) even where an APDM .h5, an NGIMU quaternion.csv or an Xsens "
            "export holds its own"
        ),
    ] = None,
    imu_drift_window: Annotated[
        float | None,
        typer.Option(
            help="with --imu-calibration auto: re-estimate each heading over windows of this many s"
        ),
    ] = None,
    imu_drift_knots: Annotated[
        float | None,
        typer.Option(
            help="with --imu-calibration auto: each heading's drift as one piecewise-linear "
            "track over the capture, knots this many s apart (default: a linear trend over the "
            "capture; 0: one fixed heading)"
        ),
    ] = None,
    robust: Annotated[bool | None, typer.Option(help="robust triangulation")] = None,
    min_confidence: Annotated[
        float | None, typer.Option(help="detections below it are ignored")
    ] = None,
    max_reprojection_error: Annotated[
        float | None,
        typer.Option(help="px; triangulated keypoints reprojecting worse are dropped (inf: off)"),
    ] = None,
    max_bone_deviation: Annotated[
        float | None,
        typer.Option(help="fraction; joints whose bone is off by more are dropped (inf: off)"),
    ] = None,
    select: Annotated[str | None, typer.Option(help="person per file: confidence or track")] = None,
    imus: Annotated[
        str | None,
        typer.Option(
            help="IMU sensors of the CSV to use, comma-separated, or an IMU set name such as "
            "limbs8 (default: all)"
        ),
    ] = None,
    bone_lengths: Annotated[
        str | None,
        typer.Option(
            help="bone lengths in mm, comma-separated, one per joint in skeleton order (root 0)"
        ),
    ] = None,
    filter: Annotated[
        str | None,
        typer.Option(
            help="temporal filter in kinematic space: none, butterworth, kalman, one-euro"
        ),
    ] = None,
    cutoff: Annotated[float | None, typer.Option(help="the filter's cut-off, Hz")] = None,
    filter_space: Annotated[
        str | None,
        typer.Option(
            help="filter bone rotations after fusion (global, local) or the triangulated "
            "joints before the fit (positions)"
        ),
    ] = None,
    max_gap: Annotated[
        int | None, typer.Option(help="fill gaps up to this many frames (0: off)")
    ] = None,
    pelvis_imu: Annotated[
        str | None, typer.Option(help="the CSV sensor on the pelvis: the root orientation")
    ] = None,
    check_order: Annotated[
        bool | None, typer.Option(help="verify the camera order against the rig")
    ] = None,
    fit: Annotated[
        str | None,
        typer.Option(
            help="skeleton fit: ik (canonical, the paper's), lsq (robust least squares to the "
            "triangulated joints, lengths fitted) or reprojection (to the 2D detections)"
        ),
    ] = None,
    person: Annotated[
        str | None,
        typer.Option(
            help="several people: associate them across views and over time, fuse person N (0: the "
            "one seen longest) or 'all' (each into OUT/person_N)"
        ),
    ] = None,
    input_format: Annotated[
        str | None,
        typer.Option(
            "--format",
            help="detections: auto, openpose, mmpose, alphapose, easymocap, deeplabcut, "
            "freemocap or yolo (layout: "
            "the file's "
            "own unless --layout is given)",
        ),
    ] = None,
    trc_markers: Annotated[
        str | None,
        typer.Option(
            help="TRC marker names: joints (the skeleton's) or pose2sim (Pose2Sim's marker set)"
        ),
    ] = None,
    bvh_unit: Annotated[str | None, typer.Option(help="BVH length unit: cm, m or mm")] = None,
    exports: Annotated[
        str | None,
        typer.Option(
            help="the files to write, comma-separated, of csv, npz, json, trc, c3d, mot, bvh, html "
            "(default: all; a long capture's json is the largest)"
        ),
    ] = None,
    imu_time_unit: Annotated[
        str | None, typer.Option(help="unit of the IMU CSV's time column: s, ms, us or ns")
    ] = None,
    world_up: Annotated[
        str | None,
        typer.Option(
            help="the rig's up: z (default), an axis (-y: aniposelib's first-camera world), "
            "'ux,uy,uz', or auto (the subject's legs); the outputs are turned so that it is z"
        ),
    ] = None,
    camera_offsets: Annotated[
        str | None,
        typer.Option(
            help="cameras not started together: how many frames each camera's numbering runs "
            "ahead ('0,0,3,0': the third camera's frame f+3 is the others' f; fractions "
            "interpolate: '0,0,2.5,0') or auto (found from the detections, to a fraction of a "
            "frame); unset, they are checked"
        ),
    ] = None,
    rig_units: Annotated[
        str | None,
        typer.Option(
            help="the rig file's translation unit: m, mm or auto (the file's translation_unit "
            "entry, else the cameras' span)"
        ),
    ] = None,
    overwrite: Annotated[
        bool,
        typer.Option(
            "--overwrite", help="write into a non-empty --out folder fusepose did not write"
        ),
    ] = False,
) -> None:
    """Fuse a capture: 2D detections + camera rig (+ IMU files) -> 3D poses and exports."""
    from rich.console import Console

    from fusepose._cli_errors import user_errors
    from fusepose.capture.config import read_config, resolve_options
    from fusepose.io.folders import check_output_folder
    from fusepose.io.progress import showing_progress, step

    given: dict[str, Any] = {k: v for k, v in locals().items() if k not in ("config", "overwrite")}
    from fusepose.capture.projects import discover_project

    with user_errors():
        given["keypoints"] = [str(p) for p in keypoints] if keypoints else None
        given["imus"] = _names(imus)
        given["exports"] = _names(exports)
        given["bone_lengths"] = _numbers(bone_lengths, "--bone-lengths")
        given["imu_time_offset"] = _seconds_or_auto(imu_time_offset)
        opts = resolve_options(read_config(config) if config else {}, given)
        if opts["rig"] is not None and not opts["keypoints"]:  # a Pose2Sim/EasyMocap folder
            found = discover_project(opts["rig"])
            if found is not None:
                typer.echo(_found_line(Path(opts["rig"]), *found), err=True)
                _project_fps(Path(opts["rig"]), opts)
                opts["rig"], opts["keypoints"] = str(found[0]), [str(k) for k in found[1]]
        _check_options(opts)
    out = Path(opts["out"])
    # ModuleNotFoundError: an optional reader's package missing (h5py), its message the pip line
    with warnings.catch_warnings(record=True) as caught, user_errors(ModuleNotFoundError):
        warnings.simplefilter("always")
        try:
            check_output_folder(out, overwrite, "--out")
            with showing_progress(Console(stderr=True), "fusepose fuse"):  # on a terminal
                results = _run(opts)
                step("writing the exports")
                written = _save(results, opts, out)
        finally:
            _echo_warnings(caught)
    if opts["person"] == "all":
        for kind, path in written.items():
            typer.echo(f"{kind}: {path}")
        for n, r in results.items():
            for line in _imu_lines(r.diagnostics):
                typer.echo(f"person {n}: {line}")
        return
    result = next(iter(results.values()))
    summary = {
        k: v
        for k, v in result.diagnostics.items()
        if k not in ("frames_without_detection", "warnings", "imu_calibration")
    }
    typer.echo(json.dumps(summary, indent=1))
    for line in _imu_lines(result.diagnostics):
        typer.echo(line)
    for kind, path in written.items():
        typer.echo(f"{kind}: {path}")


def _save(results: dict[int, Any], opts: dict[str, Any], out: Path) -> dict[str, Path]:
    """Every person's exports and ``fuse.toml`` into ``out`` as one set (a staging folder
    swapped into place): ``{what: path}``."""
    from fusepose.capture.config import write_config
    from fusepose.io.folders import folder_transaction, relocate

    with folder_transaction(out) as stage:
        if opts["person"] == "all":
            written = {}
            for n, r in results.items():
                r.save(stage / f"person_{n}", **_saving(opts, r))
                written[f"person {n}"] = stage / f"person_{n}"
        else:
            result = next(iter(results.values()))
            written = result.save(stage, **_saving(opts, result))
        written["config"] = write_config(stage / "fuse.toml", opts)
    return relocate(written, stage, out)


def _check_options(opts: dict[str, Any]) -> None:
    """The resolved options the run cannot start without: ValueError naming the option."""
    if opts["rig"] is None or not opts["keypoints"]:
        raise ValueError(
            "give the rig file and the keypoint folders (or rig/keypoints in --config), or a "
            "Pose2Sim, EasyMocap or FreeMoCap project folder"
        )
    if opts["method"] != "none" and (opts["imu"] is None or opts["calibration"] is None):
        raise ValueError(
            f"--method {opts['method']} needs --imu and --imu-calibration (or "
            "--calibration): a file or 'auto'; or use --method none"
        )
    if opts["trc_markers"] not in ("joints", "pose2sim"):
        raise ValueError(f"--trc-markers must be joints or pose2sim, got {opts['trc_markers']!r}")
    if opts["bvh_unit"] not in ("cm", "m", "mm"):
        raise ValueError(f"--bvh-unit must be cm, m or mm, got {opts['bvh_unit']!r}")
    from fusepose.capture.result import EXPORT_FORMATS

    unknown = sorted(set(opts["exports"] or ()) - set(EXPORT_FORMATS))
    if unknown or opts["exports"] == []:
        raise ValueError(
            f"--exports: {', '.join(unknown) or 'none given'}; choose among "
            + ", ".join(EXPORT_FORMATS)
        )


def _saving(opts: dict[str, Any], result) -> dict[str, Any]:
    """The export options of :meth:`CaptureResult.save`."""
    from fusepose.capture.result import EXPORT_FORMATS

    markers = None if opts["trc_markers"] == "joints" else opts["trc_markers"]
    return {
        "fps": result.diagnostics["fps"],
        "trc_markers": markers,
        "bvh_unit": opts["bvh_unit"],
        "formats": tuple(opts["exports"] or EXPORT_FORMATS),
    }


def _project_fps(project: Path, opts: dict[str, Any]) -> None:
    """The frame rate a Pose2Sim or FreeMoCap project states, into ``opts`` where ``--fps`` is
    not given (said on stderr), or a line on stderr where ``--fps`` contradicts it."""
    from fusepose.capture.project_rates import project_frame_rate

    stated = project_frame_rate(project)
    if stated is None:
        return
    fps, note = stated
    if opts["fps"] is None:
        if fps is not None:
            opts["fps"] = fps
        typer.echo(f"{project}: fps {fps:g} from {note}" if fps else note, err=True)
    elif fps is not None and abs(opts["fps"] - fps) > 1e-6 * fps:
        typer.echo(
            f"warning: --fps {opts['fps']:g} given, the project says {fps:g} ({note})", err=True
        )


def _found_line(project: Path, rig: Path, sources: list[Path]) -> str:
    """What was found in a project folder, relative to it (the rig may lie above it)."""

    def rel(p: Path) -> str:
        try:
            return str(p.relative_to(project))
        except ValueError:
            return str(p)

    where = sorted({rel(s.parent) for s in sources})
    names = ", ".join(s.name for s in sources)
    return f"{project}: rig {rel(rig)}; detections in {', '.join(where)}: {names}"


def _run(opts: dict[str, Any]) -> dict[int, Any]:
    """``{person: CaptureResult}`` of the resolved options: ``fuse_capture`` of the one person
    of OpenPose folders, or :func:`fusepose.capture.sources.fuse_people` of several people or
    other formats."""
    import torch

    from fusepose.capture.pipeline import fuse_capture
    from fusepose.capture.sources import detect_format, fuse_people

    lengths = opts["bone_lengths"]
    options = dict(
        skeleton=opts["skeleton"],
        method=opts["method"],
        threshold=opts["threshold"],
        robust=opts["robust"],
        layout=opts["layout"],
        fps=opts["fps"],
        imu_time_offset=opts["imu_time_offset"],
        imus=opts["imus"],
        quat_order=opts["quat_order"],
        imu_map=opts["imu_map"],
        imu_ahrs=opts["imu_ahrs"],
        auto_window_s=opts["imu_drift_window"],
        auto_drift_knots_s=opts["imu_drift_knots"],
        min_confidence=opts["min_confidence"],
        max_reprojection_error=_off_if_inf(opts["max_reprojection_error"]),
        max_bone_deviation=_off_if_inf(opts["max_bone_deviation"]),
        select=opts["select"],
        bone_lengths=None if lengths is None else torch.tensor(lengths, dtype=torch.float64),
        filter=opts["filter"],
        cutoff=opts["cutoff"],
        filter_space=opts["filter_space"],
        max_gap=opts["max_gap"],
        pelvis_imu=opts["pelvis_imu"],
        check_order=opts["check_order"],
        fit=opts["fit"],
        imu_time_unit=opts["imu_time_unit"],
        world_up=opts["world_up"],
        camera_offsets=opts["camera_offsets"],
        rig_units=opts["rig_units"],
    )
    person, fmt, keypoints = opts["person"], opts["input_format"], opts["keypoints"]
    found = detect_format(keypoints[0]) if fmt == "auto" else fmt
    if person is None and found == "openpose":
        return {
            0: fuse_capture(opts["rig"], keypoints, opts["imu"], opts["calibration"], **options)
        }
    layout = options.pop("layout")
    return fuse_people(
        opts["rig"],
        keypoints,
        person if person is not None else 0,
        layout=layout,
        input_format=fmt,
        imu_csv=opts["imu"],
        calibration=opts["calibration"],
        **options,
    )


def _off_if_inf(x: float | None) -> float | None:
    return None if x is None or math.isinf(x) else x


def _names(text: str | None) -> list[str] | None:
    return None if text is None else [t.strip() for t in text.split(",") if t.strip()]


def _numbers(text: str | None, option: str) -> list[float] | None:
    if text is None:
        return None
    try:
        return [float(t) for t in text.split(",")]
    except ValueError:
        raise ValueError(f"{option}: numbers separated by commas, got {text!r}") from None


def _echo_warnings(caught: list[warnings.WarningMessage]) -> None:
    """Each user-facing warning (``UserWarning`` and subclasses) as one line on stderr, no
    source line, no traceback; others (deprecations inside libraries) stay hidden as by default."""
    seen = set()
    for w in caught:
        if not issubclass(w.category, UserWarning):
            continue
        text = " ".join(str(w.message).split())
        if text not in seen:
            seen.add(text)
            typer.echo(f"warning: {text}", err=True)


def _seconds_or_auto(value: str | None) -> float | str | None:
    """``--imu-time-offset``: seconds or ``auto`` (None: not given)."""
    if value is None:
        return None
    if value.strip().lower() == "auto":
        return "auto"
    try:
        return float(value)
    except ValueError:
        raise ValueError(f"--imu-time-offset must be seconds or 'auto', got {value!r}") from None


def _imu_lines(diagnostics: dict) -> list[str]:
    """The IMU step on the console: the clock offset and each sensor's calibration fit."""
    lines = []
    if diagnostics.get("imu_time_offset_source") == "auto":
        lines.append(
            f"IMU time offset (auto): {diagnostics['imu_time_offset_s']:+.4f} s, speed "
            f"correlation {diagnostics['imu_time_offset_correlation']:.2f}, clock rate "
            f"{diagnostics['imu_clock_rate_ppm']:+.0f} ppm"
        )
    if diagnostics.get("imu_calibration_source") == "auto":
        if "imu_vertical_tilt_deg" in diagnostics:
            up = diagnostics.get("world_up", {})
            lines.append(
                f"IMU vertical (auto): {diagnostics['imu_vertical_tilt_deg']:.2f} deg from the "
                "world's z" + (", the world levelled to it" if up.get("up_from") == "imus" else "")
            )
        if "imu_drift_model" in diagnostics:
            lines.append(f"IMU heading drift model (auto): {diagnostics['imu_drift_model']}")
        for bone, c in diagnostics["imu_calibration"].items():
            drift = c.get("heading_drift_range_deg")
            lines.append(
                f"IMU calibration (auto) {bone}: residual {c['residual_deg']:.1f} deg, "
                f"{c['frames_used']} frames, twist from {c['twist']}"
                + ("" if drift is None else f", heading drift {drift:.1f} deg")
            )
    return lines
