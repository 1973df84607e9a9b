"""The FusePose pipeline on a user's own capture: detections + rig + IMU files -> fused poses.

:func:`fuse_capture` steps, each an existing fusepose function:

1. cameras from the rig file (:func:`fusepose.capture.vision_inputs.read_rig`: aniposelib,
   Pose2Sim and Caliscope ``.toml``, Total Capture ``.cal``, Qualisys ``.qca.txt``, EasyMocap's
   ``intri.yml``/``extri.yml``);
2. OpenPose JSON folders, one per camera in the rig's order
   (:func:`fusepose.capture.keypoints.read_openpose_folders`), or one person's detections read
   and associated across views already (MMPose, DeepLabCut, several people:
   :func:`fusepose.capture.sources.fuse_people`), undistorted
   (:meth:`fusepose.Camera.undistort_points`), keypoints under ``min_confidence`` dropped;
3. triangulation of every detector keypoint (:func:`fusepose.triangulate`, robust by default), then
   the skeleton's joints as means of triangulated keypoints
   (:func:`fusepose.capture.keypoints.map_keypoints`: midpoints are taken in 3D, where they are
   exact, not in the images);
4. bone lengths (given, or :meth:`fusepose.Skeleton.estimate_bone_lengths` of the triangulated
   capture, left/right pooled) and the subject's rest pose;
5. IMU orientations (:func:`~fusepose.capture.imu_files.read_imu_csv`, or Xsens exports)
   slerped onto the camera frame times (frame number / ``fps`` + ``imu_time_offset``, given or
   found: ``"auto"``), calibrated by Eq. 5 with the offsets of a file or found from the capture
   (``calibration="auto"``): :mod:`fusepose.capture.imu_step`;
6. ``kinefuse`` (:func:`fusepose.kine_fuse`), ``naivefuse`` (:func:`fusepose.naive_fuse`) or
   ``none`` (the triangulated pose, for a capture without IMUs).

Around them (:mod:`fusepose.capture.checks`, :mod:`~fusepose.capture.camera_sync`,
:mod:`~fusepose.capture.world_up`, :mod:`~fusepose.capture.gaps`,
:mod:`~fusepose.capture.kinematic_pass`): the camera order, the layout and the frame rate are
checked before anything is computed (errors), the cameras' sync, the world's up, the subject's
scale and the IMU figures after (warnings, also in ``diagnostics["warnings"]``); a lost root
is put back from the hips or a pelvis IMU before fusion, the vision pose optionally fitted by
least squares (``fit="lsq"``); after fusion short gaps are filled and the temporal filter runs,
both in kinematic space.

Frames where triangulation fails keep NaN joints in ``triangulated`` and are flagged
(``joint_valid``, ``valid``); the fused output fills short gaps (``filled``).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import replace
from os import PathLike
from pathlib import Path

import torch

from fusepose.capture.angles import twisted_local_rotations
from fusepose.capture.camera_sync import parse_camera_offsets, sync_cameras
from fusepose.capture.checks import (
    MIN_JOINT_VALID_FRACTION,
    cameras_named_by,
    check_scale,
    resolve_fps,
    warn,
)
from fusepose.capture.filtering import (
    FILTERS,
    SPACES,
    smooth_positions,
    smooth_rotations,
)
from fusepose.capture.gaps import recover_root
from fusepose.capture.imu_inputs import (
    _imu_names,
    _limb_imu_rotations,
    _report_imu,
    _unused_imu_options,
    _with_pelvis,
    pelvis_rotations,
    run_imu_step,
)
from fusepose.capture.imu_step import read_imu_stream, reading_imu_once
from fusepose.capture.keypoints import (
    LAYOUTS,
    CaptureDetections,
    keypoint_map,
    read_openpose_folders,
)
from fusepose.capture.kinematic_pass import FITS, fitted_vision, kinematic_pass, quality_report
from fusepose.capture.reprojection import fit_skeleton_reprojection
from fusepose.capture.result import CaptureResult
from fusepose.capture.vision_inputs import (
    _check_detections,
    _check_layout,
    _joint_detections,
    choose_layout,
    read_rig,
    skeleton_joints,
    triangulate_detections,
)
from fusepose.capture.world_up import (
    check_imu_vertical,
    orient_world,
    parse_world_up,
    turn_report,
    turn_rotations,
    world_rotation,
)
from fusepose.evaluation.metrics import bone_length_std
from fusepose.fusion import kine_fuse, naive_fuse
from fusepose.geometry.cameras import stack_projections
from fusepose.io.errors import unreadable_message
from fusepose.io.people import camera_folders
from fusepose.io.progress import step as show_step
from fusepose.skeleton import Skeleton

METHODS = ("kinefuse", "naivefuse", "adadeepfuse", "none")
#: Where the temporal filter runs: on the bone rotations after the fusion (``global``, ``local``)
#: or on the triangulated joints before the skeleton fit (``positions``).
FILTER_SPACES = (*SPACES, "positions")
#: The optional arrays of a kinematic pass, exported when present.


@reading_imu_once
def fuse_capture(
    rig_file: str | PathLike[str],
    keypoints_dirs: str | PathLike[str] | Sequence[str | PathLike[str]] | CaptureDetections,
    imu_csv: str | PathLike[str] | None = None,
    calibration: str | PathLike[str] | None = None,
    skeleton: str | Skeleton = "totalcapture16",
    bone_lengths: torch.Tensor | None = None,
    method: str = "kinefuse",
    threshold: float = 0.25,
    robust: bool = True,
    *,
    layout: str | Sequence[str] = "auto",
    keypoints_map: Mapping[str, str | Sequence[str]] | None = None,
    fps: float | None = None,
    imu_time_offset: float | str = 0.0,
    imus: Sequence[str] | None = None,
    quat_order: str = "xyzw",
    imu_map: str | PathLike[str] | None = None,
    imu_ahrs: bool = False,
    auto_window_s: float | None = None,
    auto_drift_knots_s: float | None = None,
    min_confidence: float = 0.3,
    max_reprojection_error: float | None = 40.0,
    max_bone_deviation: float | None = 0.5,
    select: str = "confidence",
    filter: str = "none",
    cutoff: float = 6.0,
    filter_space: str = "global",
    max_gap: int = 10,
    pelvis_imu: str | None = None,
    frame_times: torch.Tensor | None = None,
    check_order: bool = True,
    fit: str = "ik",
    imu_time_unit: str = "s",
    world_up: str | Sequence[float] = "z",
    camera_offsets: str | Sequence[float] | None = None,
    rig_units: str = "auto",
) -> CaptureResult:
    """Fuse a user's capture (module docstring for the steps).

    Args:
        rig_file: camera calibration (any of :func:`~fusepose.capture.vision_inputs.read_rig`).
        keypoints_dirs: one OpenPose JSON folder per camera, in the rig's camera order (a single
            folder holding one sub-folder per camera is accepted too), or detections read already
            (:class:`CaptureDetections`, e.g. one person of :mod:`fusepose.capture.sources`;
            their own layout is used).
        imu_csv, calibration: the IMU orientations (a CSV, :mod:`fusepose.capture.imu_files`, an
            OpenSense ``.sto``, an Xsens ``.mvnx``, an APDM Opal ``.h5``, or a folder of Xsens
            exports with ``imu_map``: :func:`~fusepose.capture.imu_step.read_imu_stream`) and
            their offsets file, or
            ``calibration="auto"`` to find the offsets from the capture
            (:func:`fusepose.imu.calibrate_from_vision`); required unless ``method="none"``.
        skeleton: ``"totalcapture16"``, ``"human36m17"`` or a :class:`Skeleton` (with ``layout``
            and ``keypoints_map`` covering it).
        bone_lengths: ``(J,)`` mm; estimated from the triangulated capture when None.
        method: ``"kinefuse"``, ``"naivefuse"``, ``"adadeepfuse"`` (the shipped weights) or
            ``"none"``.
        threshold: the screening angle (rad, paper 0.25).
        robust: robust triangulation (outlier views excluded).
        layout, keypoints_map: the detector's layout (``"auto"``: the preset of the files'
            keypoint count, of BODY_25B and BODY_25 the one that reads the triangulated
            keypoints better, :func:`~fusepose.capture.vision_inputs.layout_fit`;
            ``diagnostics["layout"]`` says which) and an optional map override.
        fps: camera frame rate; frame ``n`` is at ``n / fps`` s on the IMU clock, plus
            ``imu_time_offset`` (seconds, or ``"auto"``: :func:`fusepose.imu.estimate_time_offset`).
            Required unless ``frame_times`` are given (ValueError).
        imus: the sensors of the CSV to use (all by default), or the name of an IMU set
            (``"limbs8"``, :data:`fusepose.imu.IMU_SETS`).
        quat_order: the CSV's quaternion column order, ``"xyzw"`` or ``"wxyz"``.
        imu_map: the ``sensor_id,bone`` map of a folder of Xsens exports or of an APDM ``.h5``
            (whose ``Label 0`` labels name the bones without one).
        imu_ahrs: orientations from the raw samples through x-io's Fusion even where an APDM
            file or an Xsens export holds its own (:mod:`fusepose.capture.apdm`).
        auto_window_s: with ``calibration="auto"``, re-estimate each sensor's heading over windows
            of this length (heading drift; None: ``auto_drift_knots_s``'s model).
        auto_drift_knots_s: with ``calibration="auto"``, fit each sensor's heading drift over the
            whole capture as one piecewise-linear track with knots this many s apart; None (the
            default): a linear trend over the capture; 0: one fixed heading (docs/imu.md); not
            with ``auto_window_s``.
        min_confidence: detections below it are ignored.
        max_reprojection_error: triangulated keypoints reprojecting worse (px) are dropped
            (:func:`triangulate_detections`).
        max_bone_deviation: a joint whose bone length differs from ``bone_lengths`` by more than
            this fraction is dropped (NaN): two views agreeing on a wrong detection (the other
            person, an OpenPose artefact) cannot be caught otherwise. None keeps every joint.
        select: person choice per file, ``"confidence"`` or ``"track"``.
        filter: temporal filter in kinematic space (:mod:`fusepose.capture.filtering`):
            ``"none"``, ``"butterworth"``, ``"kalman"`` or ``"one-euro"``; ``cutoff`` in Hz;
            ``filter_space`` ``"global"`` (bone rotations relative to rest) or ``"local"``,
            both after the fusion, or ``"positions"``: the triangulated joints, coordinate by
            coordinate, before the skeleton fit (the order of Pose2Sim then OpenSim's IK; the
            fused pose is not filtered again, so IMU rotations that replace vision stay as
            read: for vision-only captures).
        max_gap: a joint or root lost for at most this many frames is filled in kinematic space
            (:mod:`fusepose.capture.gaps`; ``filled`` marks it); a lost root is put back from the
            seen hips. 0 fills nothing. With ``method="none"``, no filter and ``fit="ik"``, the
            triangulated pose is returned as is (no gap filling).
        pelvis_imu: a sensor of the CSV on the pelvis: the root's orientation (it turns the hip
            bones, screened like any IMU bone, and puts a lost root back from one seen hip). Its
            calibration's ``q_rest`` defaults to the identity (pelvis frame = world at rest).
        frame_times: ``(T,)`` seconds of the frames (camera clock) instead of ``frames / fps``;
            by default the detections' own ``times`` where their reader provides them.
        check_order: verify the folders' order against the rig (:mod:`fusepose.capture.checks`).
        fit: how the rest-length skeleton follows the vision joints before fusion: ``"ik"``
            (canonical IK, the paper's: each bone along its observed direction) or ``"lsq"``
            (least squares over all joints, errors do not add up along the chains: with
            ``bone_lengths`` given :func:`fusepose.capture.fitting.fit_skeleton`, else
            :func:`~fusepose.capture.fitting.fit_skeleton_lengths`, which also fits the
            capture's constant bone lengths, robustly, and replaces the median estimate in
            ``bone_lengths`` and ``rest_pose``); ``"reprojection"``: ``"lsq"``, then fitted to
            every view's detections (:func:`fusepose.capture.reprojection.
            fit_skeleton_reprojection`). ``"lsq"`` and ``"reprojection"`` run the kinematic pass
            (gap filling) even with ``method="none"`` and no filter.
        imu_time_unit: unit of the IMU CSV's time column, ``"s"``, ``"ms"``, ``"us"`` or ``"ns"``.
        world_up: the rig's up: ``"z"`` (the default), another axis (``"-y"``: aniposelib's
            first-camera world), three numbers, or ``"auto"`` (the subject's legs, a few deg off
            where the subject leans): the capture is turned so that it is z, fusepose's up, and
            every output is in that turned world (:mod:`fusepose.capture.world_up`;
            ``diagnostics["world_up"]`` holds the rotation, rig -> output). A subject standing
            far off the z so found is warned about.
        camera_offsets: cameras not started together: each camera's offset in frames (camera
            ``v``'s detection of frame ``f`` is its file's frame ``f + offset``; a fraction
            interpolates its two frames), ``"auto"`` (found from the detections, whole frames
            then fractions: :mod:`fusepose.capture.camera_sync`,
            :mod:`~fusepose.capture.subframe_sync`) or None (checked:
            a warning where shifting a camera makes the views agree far better).
            ``diagnostics["camera_offsets"]`` says what was used.
        rig_units: the rig file's translation unit, ``"m"``, ``"mm"`` or ``"auto"`` (a
            ``translation_unit`` entry of the file, else the cameras' span decides:
            :mod:`fusepose.io.rig_units`).

    Returns:
        :class:`CaptureResult`; ``diagnostics`` holds the fps, the frames without any detection
        per camera, the valid-frame fraction, the reprojection error median (px), the bone-length
        std (mm, mean over bones) of the triangulated and fused poses, the IMU replacement rate,
        the fraction of IMU readings present on the camera frames (``imu_coverage``) and the IMU
        step's offsets (:meth:`fusepose.capture.imu_step.ImuStep.diagnostics`: the time offset
        and its source, the calibration per sensor with its residual and frames used).
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if fps is not None and (not math.isfinite(fps) or fps <= 0):
        raise ValueError(f"fps must be a positive number of frames per second, got {fps}")
    if method != "none" and (imu_csv is None or calibration is None):
        raise ValueError(f"method={method!r} needs imu_csv and calibration (or use method='none')")
    choices = (
        ("filter", filter, FILTERS),
        ("filter_space", filter_space, FILTER_SPACES),
        ("fit", fit, FITS),
    )
    for name, value, allowed in choices:
        if value not in allowed:  # checked before reading anything, used or not
            raise ValueError(f"{name} must be one of {allowed}, got {value!r}")
    if auto_window_s is not None and auto_drift_knots_s is not None:
        raise ValueError(
            "imu_drift_window (auto_window_s) and imu_drift_knots (auto_drift_knots_s) are two "
            "ways of tracking the heading drift: give one"
        )
    if filter_space == "positions" and fit == "reprojection" and filter != "none":
        raise ValueError(
            "filter_space='positions' filters the triangulated joints, but fit='reprojection' "
            "fits the unfiltered 2D detections: use filter_space='global' with it"
        )
    parse_world_up(world_up)  # before reading anything
    parse_camera_offsets(camera_offsets)
    skel = Skeleton.preset(skeleton) if isinstance(skeleton, str) else skeleton
    cameras = read_rig(rig_file, rig_units)
    if isinstance(keypoints_dirs, CaptureDetections):  # read already (fusepose.capture.sources)
        det = keypoints_dirs
        kmap = keypoint_map(det.layout, skel, keypoints_map)
        dirs = list(det.cameras)
    else:
        one = isinstance(keypoints_dirs, str | PathLike)
        dirs = [keypoints_dirs] if one else list(keypoints_dirs)
        files = [str(d) for d in dirs if Path(d).is_file()]
        if files:
            raise ValueError(
                f"{files[0]} is a file: fuse_capture reads OpenPose JSON folders; other "
                "detection files (MMPose, AlphaPose, DeepLabCut, FreeMoCap) through "
                "fusepose.capture.sources.fuse_people (fusepose fuse reads them all)"
            )
        if len(dirs) == 1 and not list(Path(dirs[0]).glob("*.json")):
            dirs = camera_folders(Path(dirs[0]))
        show_step("reading detections")
        if layout == "auto":  # by the files' keypoint count, checked below where two fit
            det = read_openpose_folders(dirs, "auto", select=select)
            kmap = keypoint_map(det.layout, skel, keypoints_map)
        else:
            kmap = keypoint_map(layout, skel, keypoints_map)
            det = read_openpose_folders(dirs, kmap.layout, select=select)
    if frame_times is None:  # detections read from files that carry timestamps
        frame_times = getattr(det, "times", None)
    fps = resolve_fps(fps, frame_times)
    cameras, subset_warning = _cameras_given(cameras, dirs)
    checks_done = _check_detections(det, cameras, dirs, min_confidence, check_order)
    show_step("checking the cameras' clocks")
    det, sync_report, sync_warning = sync_cameras(det, cameras, camera_offsets, min_confidence)
    show_step("triangulating")
    points, ok, reproj = triangulate_detections(
        det, cameras, min_confidence, robust, max_reprojection_error
    )
    given_lengths = bone_lengths
    layout_used = None
    if layout == "auto":  # chosen before the skeleton: a wrong order may build none
        layout_used = choose_layout(det.layout, points, ok, skel, keypoints_map, max_bone_deviation)
        if layout_used is not None and LAYOUTS[layout_used] != det.layout:
            det = replace(det, layout=LAYOUTS[layout_used])
            kmap = keypoint_map(det.layout, skel, keypoints_map)
    tri, joint_valid, bone_lengths = skeleton_joints(
        points, ok, kmap, bone_lengths, max_bone_deviation
    )
    if layout != "auto":
        _check_layout(layout, points, ok, skel, keypoints_map, max_bone_deviation)
    rest = skel.rest_pose(bone_lengths)
    cameras, tri, world, world_report, world_warning = orient_world(
        world_up, cameras, tri, rest, skel
    )
    times = _frame_times(det.frames, fps, frame_times)
    fps = fps if fps is not None else _rate_of(times)
    result = CaptureResult(
        skel,
        method,
        det.frames,
        times,
        tri,
        tri.clone(),
        joint_valid,
        joint_valid.all(-1),
        bone_lengths,
        rest,
    )
    pelvis = None
    if pelvis_imu is not None:
        auto_cal = isinstance(calibration, str) and calibration == "auto"
        if isinstance(imu_time_offset, str) or auto_cal:
            raise ValueError(
                "pelvis_imu needs a calibration file and a time offset in seconds (not 'auto')"
            )
        pelvis = pelvis_rotations(
            imu_csv,
            calibration,
            pelvis_imu,
            times + imu_time_offset,
            quat_order,
            imu_map,
            imu_time_unit,
            imu_ahrs,
        )
        pelvis = turn_rotations(world, pelvis)
    kinematic = method != "none" or filter != "none" or fit != "ik"
    vis = tri
    if kinematic:
        show_step("fitting the skeleton")
        vis, result.root_recovered = recover_root(tri, rest, skel, pelvis, max_gap)
        if filter_space == "positions" and filter != "none":  # low-pass, then fit (Pose2Sim)
            vis = smooth_positions(vis, fps, filter, cutoff)
        vis, fitted_lengths = fitted_vision(vis, rest, skel, fit, fit_lengths=given_lengths is None)
        if fit == "reprojection":
            uv, conf = _joint_detections(det, cameras, kmap, min_confidence)
            P = stack_projections([c.to(torch.float64) for c in cameras])
            vis, lengths = fit_skeleton_reprojection(
                vis, skel, uv, conf, P, fit_lengths=given_lengths is None
            )
            vis = vis.to(tri)
            fitted_lengths = lengths.to(tri) if given_lengths is None else None
        if fitted_lengths is not None:
            result.bone_lengths, result.rest_pose = fitted_lengths, skel.rest_pose(fitted_lengths)
            rest = result.rest_pose
    step = None
    if method != "none":
        show_step("IMU offsets and clock")
        if pelvis is None:
            with warnings.catch_warnings(record=True) as imu_warned:  # into capture.json too
                warnings.simplefilter("always")
                files = (imu_csv, calibration, times, _imu_names(imus))
                more = (quat_order, imu_map, auto_window_s, imu_time_unit, auto_drift_knots_s)
                more = (*more, imu_ahrs)
                step = run_imu_step(result, *files, imu_time_offset, *more)
                if step.vertical is not None and world_report["option"] == "auto":
                    turn = world_rotation(step.vertical)  # the IMUs' up, better than the legs'
                    tri, vis = tri @ turn.to(tri).T, vis @ turn.to(vis).T
                    result.triangulated, world = tri, turn @ world
                    world_report = turn_report(world_report, turn)
                    found = step.time_offset
                    step = run_imu_step(result, *files, step.time_offset_s, *more)
                    step = replace(step, time_offset=found)
                elif step.vertical is not None:
                    world_warning = world_warning or check_imu_vertical(step.vertical)
            if not (isinstance(calibration, str) and calibration == "auto"):
                result.imu_rotations = turn_rotations(world, result.imu_rotations)
            G, joints = result.imu_rotations, result.imu_joints
        else:
            G, bones, joints = _limb_imu_rotations(
                imu_csv,
                calibration,
                skel,
                rest,
                times + imu_time_offset,
                imus,
                pelvis_imu,
                quat_order,
                imu_map,
                imu_time_unit,
                imu_ahrs,
            )
            G = turn_rotations(world, G)
            G, bones, joints = _with_pelvis(G, bones, joints, pelvis, pelvis_imu, skel)
            result.imu_rotations, result.imu_bones, result.imu_joints = G, bones, joints
        show_step(f"fusing ({method})")
        if method == "adadeepfuse":
            fr = _adadeepfuse(vis, G, joints, rest, skel)
        else:
            fuse = kine_fuse if method == "kinefuse" else naive_fuse
            fr = fuse(vis, G, joints, rest, skel, threshold=threshold)
        result.fused, result.replaced, result.angles = fr.pose, fr.replaced, fr.angles
    else:
        result.fused = vis.clone()
    if kinematic:
        show_step("filtering and filling gaps" if filter != "none" else "filling gaps")
        kinematic_pass(result, fps, filter, cutoff, filter_space, max_gap)
    if method != "none" and result.local_rotations is not None:  # the IMU twist positions lack
        if filter != "none" and filter_space != "positions":  # smoothed like the rest
            result.twist_rotations = smooth_rotations(result.imu_rotations, fps, filter, cutoff)
        twist = result.imu_rotations if result.twist_rotations is None else result.twist_rotations
        result.local_rotations = twisted_local_rotations(
            result.local_rotations, twist, result.imu_joints, rest, skel
        )
    kept = torch.isfinite(reproj)
    result.diagnostics = {
        "fps": fps,
        "layout": layout_used or (layout if isinstance(layout, str) else list(layout)),
        "frames": int(len(det.frames)),
        "frames_without_detection": {
            Path(c).name: det.frames[det.missing[:, v]].tolist() for v, c in enumerate(det.cameras)
        },
        "valid_fraction": float(result.valid.float().mean()),
        "joint_valid_fraction": float(joint_valid.float().mean()),
        "reprojection_median_px": (
            float(reproj[kept].median()) if bool(kept.any()) else float("nan")
        ),
        "bone_length_std_triangulated_mm": _mean_bone_std(tri, skel),
        "bone_length_std_fused_mm": _mean_bone_std(result.fused, skel),
        "imu_replaced_fraction": (
            float(result.replaced.float().mean()) if result.replaced is not None else 0.0
        ),
        # readings present on the camera frames: low means clocks or fps are off (imu_time_offset)
        "imu_coverage": (
            float(torch.isfinite(result.imu_rotations).all(-1).float().mean())
            if result.imu_rotations is not None
            else 0.0
        ),
    }
    result.diagnostics["world_up"] = world_report
    result.diagnostics["camera_offsets"] = sync_report
    if subset_warning is not None:
        result.diagnostics["cameras_used"] = [c.name for c in cameras]
        warn(result.diagnostics, subset_warning)
    if sync_warning is not None:
        warn(result.diagnostics, sync_warning)
    scale_warning = check_scale(result.bone_lengths, skel)
    if scale_warning is not None:
        warn(result.diagnostics, scale_warning)
    if world_warning is not None:
        warn(result.diagnostics, world_warning)
    if det.unreadable:  # warned by the reader; kept in capture.json too
        result.diagnostics["unreadable_files"] = list(det.unreadable)
        result.diagnostics.setdefault("warnings", []).append(unreadable_message(det.unreadable))
    result.diagnostics.update(
        quality_report(result, fit, (filter, filter_space, cutoff), max_gap, checks_done)
    )
    if step is not None:
        result.diagnostics.update(step.diagnostics())
        for w in imu_warned:  # the IMU step's (a clock-rate mismatch), issued again
            if issubclass(w.category, UserWarning):
                result.diagnostics.setdefault("warnings", []).append(str(w.message))
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    if method != "none":
        offset = step.time_offset_s if step is not None else float(imu_time_offset)
        stream = read_imu_stream(imu_csv, quat_order, imu_map, imu_time_unit, imu_ahrs)
        _report_imu(result.diagnostics, stream.times, times + offset)
    if result.diagnostics["joint_valid_fraction"] < MIN_JOINT_VALID_FRACTION:
        warn(
            result.diagnostics,
            f"only {result.diagnostics['joint_valid_fraction']:.0%} of the "
            "joints were triangulated: check the layout, the camera order and min_confidence",
        )
    drift = {
        "imu_drift_window (auto_window_s)": auto_window_s,
        "imu_drift_knots (auto_drift_knots_s)": auto_drift_knots_s,
    }
    for message in _unused_imu_options(method, imu_csv, calibration, imu_map, drift, imu_ahrs):
        warn(result.diagnostics, message)
    return result


def _adadeepfuse(tri, G, joints, rest, skel):
    """AdaDeepFuse with the shipped weights; readings of the model's IMU bones that the capture
    lacks are missing (NaN), a capture IMU on a bone the model has no input for is an error."""
    from fusepose.models.pretrained import load_fusion_weights

    model = load_fusion_weights(rest_pose=rest.float())
    if tuple(model.skeleton.names) != tuple(skel.names):
        raise ValueError(
            f"the shipped AdaDeepFuse weights fuse the {model.skeleton.names} "
            "skeleton; use --skeleton totalcapture16 or --method kinefuse"
        )
    q = torch.full((*G.shape[:-2], len(model.imu_joints), 4), float("nan"), dtype=torch.float32)
    for k, j in enumerate(joints):
        if j not in model.imu_joints:
            raise ValueError(
                f"the shipped AdaDeepFuse weights have no input for an IMU on "
                f"{skel.names[j]}'s bone; use --method kinefuse"
            )
        q[..., model.imu_joints.index(j), :] = G[..., k, :].float()
    with torch.no_grad():
        fr = model(tri.float(), q, None, rest.float())
    fr.pose = fr.pose.to(tri.dtype)
    return fr


def _mean_bone_std(poses: torch.Tensor, skeleton: Skeleton) -> float:
    std = bone_length_std(poses, skeleton)
    bones = torch.tensor([j for j in range(skeleton.num_joints) if skeleton.parents[j] >= 0])
    return float(std[bones].nanmean())


# ------------------------------------------------------------------ steps of fuse_capture


def _frame_times(
    frames: torch.Tensor, fps: float | None, frame_times: torch.Tensor | None
) -> torch.Tensor:
    if frame_times is None:
        return frames.to(torch.float64) / fps
    times = torch.as_tensor(frame_times, dtype=torch.float64)
    if times.shape != frames.shape:
        raise ValueError(
            f"frame_times must have one time per frame ({len(frames)}), got {tuple(times.shape)}"
        )
    return times


def _rate_of(times: torch.Tensor) -> float:
    """The frame rate of timestamps: 1 / the median interval."""
    dt = times.diff()
    if len(dt) == 0 or not bool((dt > 0).all()):
        raise ValueError("frame_times must be strictly increasing")
    return float(1.0 / dt.median())


def _cameras_given(cameras: list, sources: Sequence[object]) -> tuple[list, str | None]:
    """The rig's cameras the sources are of: all of them, or, given fewer sources, those their
    names match (:func:`fusepose.capture.checks.cameras_named_by`) with a warning saying which."""
    picks = cameras_named_by([c.name for c in cameras], [str(s) for s in sources])
    if picks is None:
        return cameras, None
    left = [c.name for i, c in enumerate(cameras) if i not in picks]
    used = [cameras[i] for i in picks]
    return used, (
        f"detections of {len(used)} of the rig's {len(cameras)} cameras, matched by name: "
        f"{', '.join(c.name for c in used)} (none given for {', '.join(left)})"
    )
