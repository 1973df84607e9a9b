"""The vision side of :func:`fusepose.capture.fuse_capture`: the rig file, the detections
undistorted and triangulated, the skeleton's joints from the keypoints, and their checks."""

from __future__ import annotations

from collections.abc import Sequence
from os import PathLike
from pathlib import Path
from typing import Any

import torch

from fusepose.capture.checks import (
    check_camera_order,
    check_pixel_coordinates,
    suggest_layout,
)
from fusepose.capture.keypoints import (
    LAYOUTS,
    LAYOUTS_BY_COUNT,
    CaptureDetections,
    KeypointMap,
    keypoint_map,
    map_keypoints,
)
from fusepose.geometry.cameras import Camera, stack_projections
from fusepose.geometry.triangulation import triangulate
from fusepose.io.caliscope import is_caliscope_toml, read_caliscope_rig
from fusepose.io.opencap import is_opencap_calibration, read_opencap_rig
from fusepose.io.opencv_yaml import easymocap_pair, read_easymocap_rig
from fusepose.io.qualisys import is_qualisys_calibration, read_qualisys_rig
from fusepose.io.rig_units import UNITS
from fusepose.io.rigs import read_toml_rig, read_totalcapture_rig
from fusepose.io.toml import read_toml
from fusepose.io.vicon import is_vicon_calibration, read_vicon_rig
from fusepose.skeleton import Skeleton


def read_rig(path: str | PathLike[str], units: str = "auto") -> list[Camera]:
    """Cameras of a rig file, told apart by name and content: ``.toml`` (Caliscope's
    ``camera_array.toml`` or project ``config.toml`` by their tables,
    :mod:`fusepose.io.caliscope`; else aniposelib/Pose2Sim), ``.cal`` (Total Capture), a
    Qualisys ``.qca.txt`` (or any XML whose root is ``<calibration>``,
    :mod:`fusepose.io.qualisys`), a Vicon ``.xcp`` (or any XML whose root is ``<Cameras>``,
    :mod:`fusepose.io.vicon`), EasyMocap's ``intri.yml`` + ``extri.yml`` (their folder or
    either file, :func:`fusepose.io.opencv_yaml.read_easymocap_rig`), or a folder of OpenCap's
    calibration pickles (:mod:`fusepose.io.opencap`).

    ``units``: the translations' unit, ``"m"``, ``"mm"`` or ``"auto"`` (the file's
    ``translation_unit`` entry, else its cameras' span: :mod:`fusepose.io.rig_units`); a Total
    Capture ``.cal`` and a Caliscope rig are metres by their format, a Qualisys or Vicon
    calibration mm: a unit that contradicts the format is an error."""
    path = Path(path)
    if units not in ("auto", *UNITS):
        raise ValueError(f"rig units must be 'auto', 'm' or 'mm', got {units!r}")
    if easymocap_pair(path) is not None:
        return read_easymocap_rig(path, units=units)
    suffix = path.suffix.lower()

    def fixed(unit: str, what: str) -> None:
        if units not in ("auto", unit):
            raise ValueError(
                f"rig file {path}: {what} holds {'metres' if unit == 'm' else 'mm'} by its "
                f"format; rig units {units!r} do not apply to it"
            )

    if path.is_dir() and is_opencap_calibration(path):
        fixed("mm", "an OpenCap calibration")
        return read_opencap_rig(path)

    if suffix == ".toml":
        if path.is_file() and is_caliscope_toml(read_toml(path)[0]):
            fixed("m", "a Caliscope rig")
            return read_caliscope_rig(path)
        return read_toml_rig(path, units=units)
    if suffix == ".cal":
        fixed("m", "a Total Capture .cal")
        return read_totalcapture_rig(path)
    if suffix in (".txt", ".xml", ".qca") and is_qualisys_calibration(path):
        fixed("mm", "a Qualisys calibration")
        return read_qualisys_rig(path)
    if suffix in (".xcp", ".xml") and is_vicon_calibration(path):
        fixed("mm", "a Vicon calibration")
        return read_vicon_rig(path)
    if suffix in (".yml", ".yaml", ".json", ".xml"):
        raise ValueError(
            f"rig file {path}: not EasyMocap's intri.yml/extri.yml pair; one camera's OpenCV "
            "calibration (camera_matrix, distortion_coefficients) holds no pose in a shared "
            "world, so it is no rig: give an aniposelib/Pose2Sim/Caliscope .toml, a .cal, a "
            "Qualisys .qca.txt, a Vicon .xcp or EasyMocap's intri.yml + extri.yml"
        )
    raise ValueError(
        f"rig file {path}: unknown format {path.suffix!r}; use .toml (aniposelib, Pose2Sim, "
        "Caliscope), .cal, a Qualisys .qca.txt, a Vicon .xcp, EasyMocap's intri.yml/extri.yml "
        "or a folder of OpenCap's calibration pickles"
    )


def triangulate_detections(
    detections: CaptureDetections,
    cameras: Sequence[Camera],
    min_confidence: float = 0.3,
    robust: bool = True,
    max_reprojection_error: float | None = 40.0,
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
        raise ValueError(
            f"{V} keypoint folders for {len(cameras)} cameras in the rig; give one "
            "folder per camera, in the rig's order"
        )
    uv = torch.stack(
        [
            c.to(torch.float64).undistort_points(detections.points[:, v])
            for v, c in enumerate(cameras)
        ],
        dim=1,
    )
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


def undistorted_detections(
    detections: CaptureDetections, cameras: Sequence[Camera], min_confidence: float = 0.3
) -> tuple[torch.Tensor, torch.Tensor]:
    """``(T, V, J_src, 2)`` undistorted pixels and ``(T, V, J_src)`` confidences (0 under
    ``min_confidence`` or where the point is missing)."""
    uv = torch.stack(
        [
            c.to(torch.float64).undistort_points(detections.points[:, v])
            for v, c in enumerate(cameras)
        ],
        dim=1,
    )
    conf = torch.where(detections.confidences >= min_confidence, detections.confidences, 0.0)
    return uv, torch.where(torch.isfinite(uv).all(-1), conf, 0.0)


def _check_detections(
    det: CaptureDetections,
    cameras: Sequence[Camera],
    dirs: Sequence[Any],
    min_confidence: float,
    check_order: bool,
) -> dict[str, Any]:
    """Pixel coordinates (:func:`fusepose.capture.checks.check_pixel_coordinates`), camera
    count and order (:func:`fusepose.capture.checks.check_camera_order`)."""
    keypoints = torch.cat([det.points, det.confidences[..., None]], -1)
    check_pixel_coordinates(
        [str(d) for d in dirs], [keypoints[:, v] for v in range(keypoints.shape[1])]
    )
    if not check_order or len(cameras) != det.points.shape[1]:
        return {"camera_order": "not checked"}
    uv, conf = undistorted_detections(det, cameras, min_confidence)
    return {"camera_order": f"verified by {check_camera_order(cameras, dirs, uv, conf)}"}


def skeleton_joints(
    points: torch.Tensor,
    ok: torch.Tensor,
    kmap: KeypointMap,
    bone_lengths: torch.Tensor | None,
    max_bone_deviation: float | None,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Triangulated keypoints ``(T, J_src, 3)`` -> skeleton joints ``(T, J, 3)`` (NaN where not
    seen or an outlier bone), ``(T, J)`` validity and the ``(J,)`` bone lengths (given, or the
    left/right pooled median of the capture)."""
    skel = kmap.skeleton
    if bone_lengths is not None and tuple(bone_lengths.shape) != (skel.num_joints,):
        raise ValueError(
            f"bone_lengths must hold one length per joint ({skel.num_joints}, root "
            f"0, in the order {list(skel.names)}), got {tuple(bone_lengths.shape)}"
        )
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
    return tri, joint_valid, bone_lengths


def layout_fit(
    points: torch.Tensor,
    ok: torch.Tensor,
    layout: str,
    skel: Skeleton,
    keypoints_map: Any = None,
    max_bone_deviation: float | None = 0.5,
) -> float:
    """How well the triangulated keypoints ``points (T, J_src, 3)`` (``ok (T, J_src)``) read as
    ``layout``: the fraction of skeleton joints triangulated minus the median over bones of the
    relative spread of their lengths over the capture (median absolute deviation over median).

    Read in the wrong order of the same count, keypoints still triangulate (each index is one
    consistent point in every view), but the "bones" join unrelated points and change length as
    the body moves; read right, each bone keeps its length to the detector's noise. A layout
    that cannot be mapped scores -1."""
    try:
        kmap = keypoint_map(layout, skel, keypoints_map)
        tri, joint_valid, _ = skeleton_joints(points, ok, kmap, None, max_bone_deviation)
    except ValueError:
        return -1.0
    lengths = skel.bone_lengths(tri)[:, [j for j, p in enumerate(skel.parents) if p >= 0]]
    median = lengths.nanmedian(0).values
    spread = (lengths - median).abs().nanmedian(0).values / median.clamp_min(1e-9)
    spread = torch.where(torch.isfinite(spread), spread, 1.0)
    return float(joint_valid.float().mean()) - float(spread.median())


def _check_layout(
    layout: str | Sequence[str],
    points: torch.Tensor,
    ok: torch.Tensor,
    skel: Skeleton,
    keypoints_map: Any,
    max_bone_deviation: float | None,
) -> None:
    """A preset layout that reads the keypoints clearly worse (:func:`layout_fit`) than another
    of the same size: ValueError naming the other."""
    if not isinstance(layout, str) or "," in layout:
        return
    given = layout.lower().replace("_", "").replace("-", "")

    def score(name: str):
        return lambda: layout_fit(points, ok, name, skel, keypoints_map, max_bone_deviation)

    candidates = {n: score(n) for n, names in LAYOUTS.items() if len(names) == points.shape[-2]}
    suggest_layout(given, score(given)(), candidates)


def choose_layout(
    names: tuple[str, ...],
    points: torch.Tensor,
    ok: torch.Tensor,
    skel: Skeleton,
    keypoints_map: Any,
    max_bone_deviation: float | None,
) -> str | None:
    """Of the presets with ``names``' keypoint count (:data:`LAYOUTS_BY_COUNT`), the one that
    reads the triangulated keypoints ``points (T, J_src, 3)`` best (:func:`layout_fit`; ties:
    the first, BODY_25B before BODY_25); None when ``names`` is no preset."""
    name = next((n for n, v in LAYOUTS.items() if v == names), None)
    presets = next((g for g in LAYOUTS_BY_COUNT.values() if name in g), ())
    if len(presets) < 2:
        return name
    scores = [layout_fit(points, ok, n, skel, keypoints_map, max_bone_deviation) for n in presets]
    return presets[max(range(len(presets)), key=lambda i: (scores[i], -i))]


def _joint_detections(
    det: CaptureDetections, cameras: Sequence[Camera], kmap: KeypointMap, min_confidence: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """The skeleton's joints in each view: ``(T, V, J, 2)`` undistorted pixels and ``(T, V, J)``
    confidences (0 below ``min_confidence``), virtual joints the mean of their sources."""
    uv = torch.stack(
        [c.to(torch.float64).undistort_points(det.points[:, v]) for v, c in enumerate(cameras)],
        dim=1,
    )
    conf = torch.where(det.confidences >= min_confidence, det.confidences, 0.0).to(uv)
    return map_keypoints(uv, torch.where(torch.isfinite(uv).all(-1), conf, 0.0), kmap)
