"""The FusePose pipeline on a user's own capture: detections + rig + IMU files -> fused poses.

:func:`fuse_capture` steps, each an existing fusepose function:

1. cameras from the rig file (:func:`fusepose.rigs.read_toml_rig` for ``.toml``,
   :func:`fusepose.rigs.read_totalcapture_rig` for ``.cal``);
2. OpenPose JSON folders, one per camera in the rig's order
   (:func:`fusepose.capture.keypoints.read_openpose_folders`), undistorted
   (:meth:`fusepose.Camera.undistort_points`), keypoints under ``min_confidence`` dropped;
3. triangulation of every detector keypoint (:func:`fusepose.triangulate`, robust by default), then
   the skeleton's joints as means of triangulated keypoints
   (:func:`fusepose.capture.keypoints.map_keypoints`: midpoints are taken in 3D, where they are
   exact, not in the images);
4. bone lengths (given, or :meth:`fusepose.Skeleton.estimate_bone_lengths` of the triangulated
   capture, left/right pooled) and the subject's rest pose;
5. IMU orientations (:func:`~fusepose.capture.imu_files.read_imu_csv`) slerped onto the camera
   frame times (frame number / ``fps`` + ``imu_time_offset``), calibrated by Eq. 5
   (:func:`fusepose.imu.calibrate`, :func:`fusepose.imu.relative_to_rest`);
6. ``kinefuse`` (:func:`fusepose.kine_fuse`), ``naivefuse`` (:func:`fusepose.naive_fuse`) or
   ``none`` (the triangulated pose, for a capture without IMUs).

Frames where triangulation fails keep NaN joints and are flagged (``joint_valid``, ``valid``);
the other frames are produced all the same.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path
from typing import Any

import torch

from fusepose.cameras import Camera, stack_projections
from fusepose.capture import export
from fusepose.capture.imu_files import (
    default_rest_frames,
    read_imu_calibration,
    read_imu_csv,
    resample_orientations,
)
from fusepose.capture.keypoints import (
    Detections,
    keypoint_map,
    map_keypoints,
    read_openpose_folders,
)
from fusepose.fusion import kine_fuse, naive_fuse
from fusepose.imu import calibrate, relative_to_rest, resolve_imu_joints
from fusepose.metrics import bone_length_std
from fusepose.rigs import read_toml_rig, read_totalcapture_rig
from fusepose.skeleton import Skeleton
from fusepose.triangulation import triangulate

METHODS = ("kinefuse", "naivefuse", "none")


@dataclass
class CaptureResult:
    """What :func:`fuse_capture` produced (``T`` frames, ``J`` joints, ``K`` IMUs).

    Attributes:
        skeleton: the target skeleton.
        frames: ``(T,)`` frame numbers; ``times`` ``(T,)`` seconds (``frames / fps``).
        triangulated: ``(T, J, 3)`` mm, NaN where not triangulated.
        fused: ``(T, J, 3)`` mm (``method="none"``: the triangulated pose).
        joint_valid: ``(T, J)`` the joint was triangulated; ``valid`` ``(T,)`` all were.
        bone_lengths: ``(J,)`` mm; ``rest_pose`` ``(J, 3)``.
        imu_bones / imu_joints: the IMU sensors used and the joints owning their bones.
        imu_rotations: ``(T, K, 4)`` ``G^imu`` on the camera frames (NaN: no reading), or None.
        replaced: ``(T, K)`` bones the fusion took from the IMU; ``angles`` ``(T, K)`` the IMU to
            vision angles (rad), or None.
        diagnostics: figures worth printing (see :func:`fuse_capture`).
    """

    skeleton: Skeleton
    method: str
    frames: torch.Tensor
    times: torch.Tensor
    triangulated: torch.Tensor
    fused: torch.Tensor
    joint_valid: torch.Tensor
    valid: torch.Tensor
    bone_lengths: torch.Tensor
    rest_pose: torch.Tensor
    imu_bones: tuple[str, ...] = ()
    imu_joints: tuple[int, ...] = ()
    imu_rotations: torch.Tensor | None = None
    replaced: torch.Tensor | None = None
    angles: torch.Tensor | None = None
    diagnostics: dict[str, Any] = field(default_factory=dict)

    def save(self, out_dir: str | PathLike[str], formats: Sequence[str] = ("csv", "npz", "json", "trc"),
             fps: float | None = None, stem: str = "capture") -> dict[str, Path]:
        """Write the exports into ``out_dir`` (each file atomically); returns ``{kind: path}``.

        ``csv``: ``<stem>_fused.csv`` and ``<stem>_triangulated.csv``; ``npz``, ``json``: every
        array and the diagnostics; ``trc``: the fused pose (metres, Pose2Sim axes).
        """
        out = Path(out_dir)
        names = self.skeleton.names
        fps = fps or float(self.diagnostics.get("fps", 30.0))
        arrays = {
            "joint_names": list(names), "parents": list(self.skeleton.parents), "frames": self.frames,
            "times": self.times, "triangulated": self.triangulated, "fused": self.fused,
            "joint_valid": self.joint_valid, "valid": self.valid, "bone_lengths": self.bone_lengths,
            "rest_pose": self.rest_pose, "imu_bones": list(self.imu_bones),
            "imu_joints": list(self.imu_joints),
        }
        for key in ("imu_rotations", "replaced", "angles"):
            if getattr(self, key) is not None:
                arrays[key] = getattr(self, key)
        written: dict[str, Path] = {}
        unknown = set(formats) - {"csv", "npz", "json", "trc"}
        if unknown:
            raise ValueError(f"unknown export formats {sorted(unknown)}; choose csv, npz, json, trc")
        if "csv" in formats:
            written["csv"] = export.write_pose_csv(out / f"{stem}_fused.csv", self.fused, names,
                                                   self.frames)
            written["csv_triangulated"] = export.write_pose_csv(
                out / f"{stem}_triangulated.csv", self.triangulated, names, self.frames)
        if "npz" in formats:
            written["npz"] = export.write_npz(out / f"{stem}.npz", arrays)
        if "json" in formats:
            meta = {"skeleton": list(names), "method": self.method, "units": "mm",
                    "diagnostics": self.diagnostics}
            written["json"] = export.write_json(out / f"{stem}.json", {**meta, **arrays})
        if "trc" in formats:
            written["trc"] = export.write_trc(out / f"{stem}_fused.trc", self.fused, names,
                                              self.frames, rate=fps)
        return written


def read_rig(path: str | PathLike[str]) -> list[Camera]:
    """Cameras of a rig file by suffix: ``.toml`` (aniposelib/Pose2Sim), ``.cal`` (Total Capture)."""
    path = Path(path)
    if path.suffix.lower() == ".toml":
        return read_toml_rig(path)
    if path.suffix.lower() == ".cal":
        return read_totalcapture_rig(path)
    raise ValueError(f"rig file {path}: unknown format {path.suffix!r}; use .toml or .cal")


def triangulate_detections(
    detections: Detections, cameras: Sequence[Camera], min_confidence: float = 0.3,
    robust: bool = True, max_reprojection_error: float | None = 40.0,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Undistort and triangulate every detector keypoint.

    Args:
        detections: ``points (T, V, J_src, 2)``, ``confidences (T, V, J_src)``.
        cameras: the ``V`` cameras, in the folders' order.
        min_confidence: keypoints below it are ignored.
        robust: :func:`fusepose.triangulate`'s outlier-view exclusion.
        max_reprojection_error: a point whose largest reprojection error (px) over the views it
            uses exceeds this is dropped (NaN): with two views an outlier cannot be voted out (the
            Pose2Sim demo has a nose 2.4 m off from one bad detection). None keeps every point.

    Returns:
        ``(T, J_src, 3)`` mm (NaN where fewer than two views), ``(T, J_src)`` validity and
        ``(T, V, J_src)`` reprojection errors in pixels.
    """
    V = detections.points.shape[1]
    if len(cameras) != V:
        raise ValueError(f"{V} keypoint folders for {len(cameras)} cameras in the rig; give one "
                         "folder per camera, in the rig's order")
    uv = torch.stack([c.to(torch.float64).undistort_points(detections.points[:, v])
                      for v, c in enumerate(cameras)], dim=1)
    conf = torch.where(detections.confidences >= min_confidence, detections.confidences, 0.0)
    conf = torch.where(torch.isfinite(uv).all(-1), conf, 0.0)
    P = stack_projections([c.to(torch.float64) for c in cameras])
    r = triangulate(uv, P, conf, return_details=True, robust=robust)
    valid = r.valid
    if max_reprojection_error is not None:
        used_err = torch.where(r.views_used, r.reprojection_error, 0.0).nan_to_num(0.0)
        valid = valid & (used_err.amax(dim=-2) <= max_reprojection_error)
    points = torch.where(valid[..., None], r.points, torch.nan)
    return points, valid, torch.where(r.views_used, r.reprojection_error, torch.nan)


def imu_rotations_on_frames(
    imu_csv: str | PathLike[str], calibration: str | PathLike[str], skeleton: Skeleton,
    rest_pose: torch.Tensor, times: torch.Tensor, imus: Sequence[str] | None = None,
    max_gap: float | None = None,
) -> tuple[torch.Tensor, tuple[str, ...], tuple[int, ...]]:
    """``G^imu`` ``(T, K, 4)`` on the frame times ``(T,)`` s from an IMU CSV and its calibration.

    ``imus`` selects sensors of the CSV (all by default); each needs offsets in ``calibration``.
    Returns the rotations, the sensor names and the joints owning their bones.
    """
    stream = read_imu_csv(imu_csv)
    bones = tuple(imus) if imus is not None else stream.bones
    missing = [b for b in bones if b not in stream.bones]
    if missing:
        raise ValueError(f"{imu_csv}: no columns for sensors {missing}; it has {list(stream.bones)}")
    cal = read_imu_calibration(calibration).select(bones)
    joints = resolve_imu_joints(skeleton, bones)
    cols = torch.tensor([stream.bones.index(b) for b in bones], dtype=torch.long)
    q = resample_orientations(stream.times, stream.quaternions[:, cols], times, max_gap=max_gap)
    q_rest = cal.q_rest if cal.q_rest is not None else default_rest_frames(skeleton, rest_pose, joints)
    G = relative_to_rest(calibrate(q, cal.q_ref.to(q), cal.q_bone.to(q)), q_rest.to(q))
    return G, bones, joints


def fuse_capture(
    rig_file: str | PathLike[str],
    keypoints_dirs: str | PathLike[str] | Sequence[str | PathLike[str]],
    imu_csv: str | PathLike[str] | None = None,
    calibration: str | PathLike[str] | None = None,
    skeleton: str | Skeleton = "totalcapture16",
    bone_lengths: torch.Tensor | None = None,
    method: str = "kinefuse",
    threshold: float = 0.25,
    robust: bool = True,
    *,
    layout: str | Sequence[str] = "body25b",
    keypoints_map: Mapping[str, str | Sequence[str]] | None = None,
    fps: float = 30.0,
    imu_time_offset: float = 0.0,
    imus: Sequence[str] | None = None,
    min_confidence: float = 0.3,
    max_reprojection_error: float | None = 40.0,
    max_bone_deviation: float | None = 0.5,
    select: str = "confidence",
) -> CaptureResult:
    """Fuse a user's capture (module docstring for the steps).

    Args:
        rig_file: camera calibration (``.toml`` or ``.cal``).
        keypoints_dirs: one OpenPose JSON folder per camera, in the rig's camera order (a single
            folder holding one sub-folder per camera is accepted too).
        imu_csv, calibration: the IMU orientation CSV and its offsets file
            (:mod:`fusepose.capture.imu_files`); required unless ``method="none"``.
        skeleton: ``"totalcapture16"``, ``"human36m17"`` or a :class:`Skeleton` (with ``layout``
            and ``keypoints_map`` covering it).
        bone_lengths: ``(J,)`` mm; estimated from the triangulated capture when None.
        method: ``"kinefuse"``, ``"naivefuse"`` or ``"none"``.
        threshold: the screening angle (rad, paper 0.25).
        robust: robust triangulation (outlier views excluded).
        layout, keypoints_map: the detector's layout and an optional map override.
        fps: camera frame rate; frame ``n`` is at ``n / fps`` s on the IMU clock, plus
            ``imu_time_offset``.
        imus: the sensors of the CSV to use (all by default).
        min_confidence: detections below it are ignored.
        max_reprojection_error: triangulated keypoints reprojecting worse (px) are dropped
            (:func:`triangulate_detections`).
        max_bone_deviation: a joint whose bone length differs from ``bone_lengths`` by more than
            this fraction is dropped (NaN): two views agreeing on a wrong detection (the other
            person, an OpenPose artefact) cannot be caught otherwise. None keeps every joint.
        select: person choice per file, ``"confidence"`` or ``"track"``.

    Returns:
        :class:`CaptureResult`; ``diagnostics`` holds the fps, the frames without any detection
        per camera, the valid-frame fraction, the reprojection error median (px), the bone-length
        std (mm, mean over bones) of the triangulated and fused poses, the IMU replacement rate and
        the fraction of IMU readings present on the camera frames (``imu_coverage``).
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if method != "none" and (imu_csv is None or calibration is None):
        raise ValueError(f"method={method!r} needs imu_csv and calibration (or use method='none')")
    skel = Skeleton.preset(skeleton) if isinstance(skeleton, str) else skeleton
    cameras = read_rig(rig_file)
    dirs = [keypoints_dirs] if isinstance(keypoints_dirs, str | PathLike) else list(keypoints_dirs)
    if len(dirs) == 1 and not list(Path(dirs[0]).glob("*.json")):
        dirs = sorted(p for p in Path(dirs[0]).iterdir() if p.is_dir())
    kmap = keypoint_map(layout, skel, keypoints_map)
    det = read_openpose_folders(dirs, kmap.layout, select=select)
    points, ok, reproj = triangulate_detections(det, cameras, min_confidence, robust,
                                                  max_reprojection_error)
    tri, conf = map_keypoints(points, ok.to(points.dtype), kmap)
    joint_valid = conf > 0
    if bone_lengths is None:
        bone_lengths = skel.estimate_bone_lengths(tri, symmetric=True, valid=joint_valid)
        if not bool(torch.isfinite(bone_lengths).all()):
            bad = [skel.names[j] for j in (~torch.isfinite(bone_lengths)).nonzero()[:, 0].tolist()]
            raise ValueError(f"bones {bad} were never triangulated; give bone_lengths")
    bone_lengths = bone_lengths.to(tri)
    if max_bone_deviation is not None:  # a joint whose bone is far too long or short is an outlier
        ratio = skel.bone_lengths(tri) / bone_lengths.clamp_min(1e-9)
        has_bone = torch.tensor([p >= 0 for p in skel.parents], device=tri.device)
        bad = ((ratio - 1.0).abs() > max_bone_deviation) & has_bone
        joint_valid = joint_valid & ~bad
        tri = torch.where(joint_valid[..., None], tri, torch.nan)
    rest = skel.rest_pose(bone_lengths)
    times = det.frames.to(torch.float64) / fps
    result = CaptureResult(skel, method, det.frames, times, tri, tri.clone(), joint_valid,
                           joint_valid.all(-1), bone_lengths, rest)
    if method != "none":
        G, bones, joints = imu_rotations_on_frames(imu_csv, calibration, skel, rest,
                                                   times + imu_time_offset, imus)
        fuse = kine_fuse if method == "kinefuse" else naive_fuse
        fr = fuse(tri, G, joints, rest, skel, threshold=threshold)
        result.fused, result.imu_rotations = fr.pose, G
        result.imu_bones, result.imu_joints = bones, joints
        result.replaced, result.angles = fr.replaced, fr.angles
    kept = torch.isfinite(reproj)
    result.diagnostics = {
        "fps": fps,
        "frames": int(len(det.frames)),
        "frames_without_detection": {c: det.frames[det.missing[:, v]].tolist()
                                     for v, c in enumerate(det.cameras)},
        "valid_fraction": float(result.valid.float().mean()),
        "joint_valid_fraction": float(joint_valid.float().mean()),
        "reprojection_median_px": float(reproj[kept].median()) if bool(kept.any()) else float("nan"),
        "bone_length_std_triangulated_mm": _mean_bone_std(tri, skel),
        "bone_length_std_fused_mm": _mean_bone_std(result.fused, skel),
        "imu_replaced_fraction": (float(result.replaced.float().mean())
                                  if result.replaced is not None else 0.0),
        # readings present on the camera frames: low means clocks or fps are off (imu_time_offset)
        "imu_coverage": (float(torch.isfinite(result.imu_rotations).all(-1).float().mean())
                         if result.imu_rotations is not None else 0.0),
    }
    return result


def _mean_bone_std(poses: torch.Tensor, skeleton: Skeleton) -> float:
    std = bone_length_std(poses, skeleton)
    bones = torch.tensor([j for j in range(skeleton.num_joints) if skeleton.parents[j] >= 0])
    return float(std[bones].nanmean())
