"""Checks of a capture that turn silent wrong results into errors or warnings.

- :func:`check_camera_order`: the keypoint folders must be given in the rig's camera order. The
  rig's camera names are matched with the folders' names and their files' name prefixes
  (``cam01`` ~ ``cam1_json`` ~ ``cam01.0000.json``); where names say nothing, the order is
  checked by reprojection (:func:`order_by_reprojection`): an order reprojecting far worse than
  a permutation of it is an error suggesting that permutation.
- :func:`cameras_named_by`: detections of only some of the rig's cameras are matched to them by
  name (a camera left out on purpose, its detections bad), else the count is an error.
- :func:`check_views_order`: the same before the people of several-person detections are
  associated (the association needs the right order), on each camera's most confident person.
- :func:`check_pixel_coordinates`: detections in normalised coordinates (OpenPose's
  ``--keypoint_scale 3`` or ``4``) are an error saying so, not a capture where no bone
  triangulates.
- :func:`suggest_layout`: a layout whose joints do not triangulate (BODY_25 read as BODY_25B...)
  is an error naming the layout that does.
- :func:`imu_warnings`: IMU coverage, time overlap and replacement rate outside sane ranges.
- :func:`resolve_fps`: the frame rate is required unless the detections carry timestamps.
- :func:`check_scale`: bone lengths far from the skeleton's typical ones (a rig read in the
  wrong unit: every length 1000x or 0.001x).

Warnings are :class:`CaptureWarning` and go into ``capture.json`` too (:func:`warn`).
"""

from __future__ import annotations

import itertools
import re
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import torch

from fusepose.geometry.cameras import Camera, stack_projections
from fusepose.geometry.triangulation import triangulate
from fusepose.io.people import PeopleFrames
from fusepose.skeleton import Skeleton

#: Sane ranges: below / above these a capture is reported.
MIN_IMU_COVERAGE = 0.5
MIN_TIME_OVERLAP = 0.9
MAX_REPLACED_FRACTION = 0.5
MIN_JOINT_VALID_FRACTION = 0.5
#: The subject's bone lengths over the skeleton's typical ones (median ratio) outside this range
#: are reported: a child is about 0.6, a tall adult 1.2; a unit error is 1000, 10 or 25.4 off.
SCALE_RANGE = (0.4, 2.5)


class CaptureWarning(UserWarning):
    """A capture that ran but whose result is suspect (the message says why and what to do)."""


def warn(diagnostics: dict[str, Any], message: str) -> None:
    """Record ``message`` in ``diagnostics["warnings"]``; issue it as a :class:`CaptureWarning`."""
    diagnostics.setdefault("warnings", []).append(message)
    warnings.warn(message, CaptureWarning, stacklevel=3)


# ------------------------------------------------------------------ camera order
_FRAME_NUM = re.compile(r"\d+(?!.*\d)")


def _norm(name: str) -> str:
    """``"Cam_01"`` -> ``"cam1"``, ``"cam1_json"`` -> ``"cam1"``: comparable camera names."""
    s = re.sub(r"[^a-z0-9]", "", name.lower())
    s = re.sub(r"(json|keypoints|pose|openpose)$", "", s)
    return re.sub(r"\d+", lambda m: str(int(m.group())), s)


def _file_prefix(folder: Path) -> str:
    """The name part before the frame number of a folder's first ``.json`` file ('' if none)."""
    first = next(iter(sorted(folder.glob("*.json"))), None)
    if first is None:
        return ""
    stem = first.name.removesuffix(".json").removesuffix("_keypoints")
    m = _FRAME_NUM.search(stem)
    return stem[: m.start()] if m else stem


def folder_labels(folders: Sequence[str | Path]) -> list[set[str]]:
    """Per folder, its comparable names: the folder's own and its files' prefix."""
    out = []
    for f in folders:
        p = Path(f)
        out.append({n for n in (_norm(p.name), _norm(_file_prefix(p))) if n})
    return out


def order_from_names(
    camera_names: Sequence[str], folders: Sequence[str | Path]
) -> list[int] | None:
    """``order[i]`` = the folder matching rig camera ``i`` by name, or None where names do not
    decide (a name missing, not unique, or not found)."""
    rig = [_norm(n) for n in camera_names]
    if not all(rig) or len(set(rig)) != len(rig):
        return None
    labels = folder_labels(folders)
    order = []
    for name in rig:
        hits = [v for v, lab in enumerate(labels) if name in lab]
        if len(hits) != 1:
            return None
        order.append(hits[0])
    return order if len(set(order)) == len(order) else None


def cameras_named_by(
    camera_names: Sequence[str], sources: Sequence[str | Path]
) -> list[int] | None:
    """Fewer sources than the rig has cameras: the rig camera each source names (as
    :func:`order_from_names` matches them), in the sources' order, or None where a source names
    no camera or more than one (the user then gives one source per camera, or the rig's)."""
    if len(sources) >= len(camera_names):
        return None
    rig = [_norm(n) for n in camera_names]
    if not all(rig) or len(set(rig)) != len(rig):
        return None
    picks = []
    for label in folder_labels(sources):
        hits = [i for i, name in enumerate(rig) if name in label]
        if len(hits) != 1:
            return None
        picks.append(hits[0])
    return picks if len(set(picks)) == len(picks) else None


def _median_reprojection(uv: torch.Tensor, conf: torch.Tensor, P: torch.Tensor) -> float:
    r = triangulate(uv, P, conf, return_details=True)
    err = torch.where(r.views_used & r.valid[..., None, :], r.reprojection_error, torch.nan)
    ok = torch.isfinite(err)
    return float(err[ok].median()) if bool(ok.any()) else float("inf")


def order_by_reprojection(
    uv: torch.Tensor,
    conf: torch.Tensor,
    cameras: Sequence[Camera],
    frames: int = 20,
    max_views: int = 6,
) -> tuple[float, float, tuple[int, ...]]:
    """Median reprojection error (px) of the given order and of the best permutation of the views.

    Args:
        uv: ``(T, V, J, 2)`` undistorted pixels (NaN: missing); ``conf`` ``(T, V, J)``.
        cameras: the ``V`` cameras the views are given for.
        frames: the most complete frames used.
        max_views: more views are not permuted (the given order's error is returned as best).

    Returns:
        ``(given, best, permutation)``: ``permutation[i]`` the view that camera ``i`` should get.
    """
    T, V = uv.shape[:2]
    seen = (conf > 0).sum((1, 2))
    pick = seen.argsort(descending=True)[: min(frames, T)]
    uv, conf = uv[pick], conf[pick]
    P = stack_projections([c.to(torch.float64) for c in cameras])
    given = _median_reprojection(uv, conf, P)
    best, best_perm = given, tuple(range(V))
    if V > max_views:
        return given, best, best_perm
    for perm in itertools.permutations(range(V)):
        if perm == best_perm:
            continue
        e = _median_reprojection(uv[:, list(perm)], conf[:, list(perm)], P)
        if e < best:
            best, best_perm = e, perm
    return given, best, best_perm


def check_camera_order(
    cameras: Sequence[Camera],
    folders: Sequence[str | Path],
    uv: torch.Tensor,
    conf: torch.Tensor,
    ratio: float = 2.0,
    min_px: float = 10.0,
) -> str:
    """Raise ValueError when the folders are not in the rig's camera order (module docstring).

    Returns how the order was verified: ``"names"`` or ``"reprojection"``.
    """
    names = [c.name for c in cameras]
    order = order_from_names(names, folders)
    label = [Path(f).name for f in folders]
    if order is not None:
        if order != list(range(len(order))):
            pairs = ", ".join(
                f"rig camera {names[i]} is {label[v]}, given #{v + 1}"
                for i, v in enumerate(order)
                if v != i
            )
            raise ValueError(
                f"keypoint folders are not in the rig's camera order (by their names: {pairs}); "
                f"give them as {' '.join(label[v] for v in order)}"
            )
        return "names"
    given, best, perm = order_by_reprojection(uv, conf, cameras)
    if given > ratio * best and given - best > min_px:
        raise ValueError(
            f"keypoint folders look out of the rig's camera order: median reprojection "
            f"{given:.1f} px as given, {best:.1f} px in the order "
            f"{' '.join(label[v] for v in perm)} (rig cameras {' '.join(names)}); give them in "
            "the rig's order"
        )
    return "reprojection"


def best_single_person(
    views: Sequence[PeopleFrames], cameras: Sequence[Camera], min_confidence: float = 0.3
) -> tuple[torch.Tensor, torch.Tensor]:
    """Each camera's most confident person per frame (sum of its keypoint confidences of at least
    ``min_confidence``), undistorted, on the union of the views' frames -> ``uv (T, V, K, 2)``
    (NaN: missing) and ``conf (T, V, K)`` (0: missing). Needs no association of people."""
    frames = sorted(set().union(*(v.frames for v in views)))
    K = next((v.num_keypoints for v in views if v.num_keypoints is not None), 0)
    T, V = len(frames), len(views)
    uv = torch.full((T, V, K, 2), torch.nan, dtype=torch.float64)
    conf = torch.zeros(T, V, K, dtype=torch.float64)
    row = {n: t for t, n in enumerate(frames)}
    for v, view in enumerate(views):
        for n, people in zip(view.frames, view.people, strict=True):
            if not people.shape[0]:
                continue
            c = people[..., 2].nan_to_num(0.0)
            ok = (c >= min_confidence) & torch.isfinite(people).all(-1)
            best = int(torch.where(ok, c, 0.0).sum(-1).argmax())
            good = ok[best]
            uv[row[n], v] = torch.where(good[:, None], people[best, :, :2], torch.nan)
            conf[row[n], v] = torch.where(good, c[best], 0.0)
    for v, cam in enumerate(cameras):
        fixed = cam.to(torch.float64).undistort_points(uv[:, v].nan_to_num(0.0))
        seen = (conf[:, v] > 0) & torch.isfinite(fixed).all(-1)  # NaN: past a lens model's fold
        uv[:, v] = torch.where(seen[..., None], fixed, torch.nan)
        conf[:, v] = torch.where(seen, conf[:, v], 0.0)
    return uv, conf


def check_views_order(
    cameras: Sequence[Camera],
    sources: Sequence[str | Path],
    views: Sequence[PeopleFrames],
    min_confidence: float = 0.3,
) -> str:
    """:func:`check_camera_order` of several-person detections before their association: by the
    rig's and the sources' names, else by the reprojection of each camera's most confident
    person (:func:`best_single_person`). Raises ValueError naming the order to give."""
    if len(cameras) != len(views):
        return "not checked"
    uv, conf = best_single_person(views, cameras, min_confidence)
    return check_camera_order(cameras, sources, uv, conf)


def check_pixel_coordinates(
    names: Sequence[str], keypoints: Sequence[torch.Tensor], min_points: int = 10
) -> None:
    """Refuse cameras whose detections are not in pixels.

    Args:
        names: the ``V`` cameras' sources (their names go into the message).
        keypoints: per camera ``(..., 3)`` ``x, y, confidence`` of all its detections.
        min_points: fewer seen keypoints (finite, confidence > 0, not OpenPose's ``(0, 0)``) than
            this say nothing.

    Raises:
        ValueError: naming the cameras every seen keypoint of which lies within ``[-1, 1]``: a
            person is never that small in pixels; OpenPose writes ``[0, 1]`` or ``[-1, 1]`` with
            ``--keypoint_scale 3`` or ``4``.
    """
    bad = []
    for name, k in zip(names, keypoints, strict=True):
        k = k.reshape(-1, 3)
        seen = torch.isfinite(k).all(-1) & (k[:, 2] > 0) & (k[:, :2] != 0).any(-1)
        xy = k[seen, :2]
        if xy.shape[0] >= min_points and bool((xy.abs() <= 1.0).all()):
            bad.append(f"{name} ({xy.shape[0]} keypoints)")
    if bad:
        raise ValueError(
            f"every keypoint detected in {', '.join(bad)} lies within [-1, 1]: normalised "
            "coordinates, not pixels (OpenPose --keypoint_scale 3 or 4?); fusepose needs the "
            "detector's pixels in the source images (OpenPose's default, --keypoint_scale 0)"
        )


# ------------------------------------------------------------------ layout
def suggest_layout(
    layout_name: str,
    fit: float,
    candidates: dict[str, Callable[[], float]],
    margin: float = 0.1,
) -> None:
    """Raise ValueError when another layout reads the detections clearly better (on the
    Pose2Sim demo's BODY_25B detections: 0.94, read as BODY_25 0.63).

    Args:
        layout_name: the layout given.
        fit: how well it reads them, at most 1
            (:func:`fusepose.capture.vision_inputs.layout_fit`: the fraction of joints
            triangulated minus the bones' relative length spread).
        candidates: ``{layout: () -> its fit}`` for layouts of the same size.
        margin: how much better another layout must be.
    """
    if fit >= 1.0 - margin / 4:
        return
    scores = {name: fn() for name, fn in candidates.items() if name != layout_name}
    if not scores:
        return
    best = max(scores, key=scores.__getitem__)
    if scores[best] > fit + margin:
        raise ValueError(
            f"layout {layout_name!r} reads the detections with a fit of {fit:.2f} (joints "
            f"triangulated minus the spread of the bone lengths), {best!r} with "
            f"{scores[best]:.2f}: the detections look like {best!r} (give --layout {best})"
        )


# ------------------------------------------------------------------ IMU, fps
def time_overlap(imu_times: torch.Tensor, frame_times: torch.Tensor) -> float:
    """Fraction of the camera frames (on the IMU clock) inside the IMU recording's time span."""
    if len(frame_times) == 0 or len(imu_times) == 0:
        return 0.0
    lo, hi = float(imu_times.min()), float(imu_times.max())
    return float(((frame_times >= lo) & (frame_times <= hi)).double().mean())


def imu_warnings(
    diagnostics: dict[str, Any],
    overlap: float,
    imu_span: tuple[float, float],
    frame_span: tuple[float, float],
) -> None:
    """Warn (:func:`warn`) on IMU figures outside the sane ranges of this module."""
    cov, rep = diagnostics.get("imu_coverage", 1.0), diagnostics.get("imu_replaced_fraction", 0.0)
    if overlap < MIN_TIME_OVERLAP:
        warn(
            diagnostics,
            f"the IMU recording ({imu_span[0]:.2f}-{imu_span[1]:.2f} s) covers "
            f"{overlap:.0%} of the camera frames ({frame_span[0]:.2f}-{frame_span[1]:.2f} s on "
            "the IMU clock): check --imu-time-offset and --fps",
        )
    if cov < MIN_IMU_COVERAGE:
        warn(
            diagnostics,
            f"IMU readings on only {cov:.0%} of the camera frames: the rest is "
            "vision only (check --imu-time-offset, --fps and gaps in the IMU file)",
        )
    if rep > MAX_REPLACED_FRACTION:
        warn(
            diagnostics,
            f"the IMUs replaced {rep:.0%} of the vision bones: IMU calibration or "
            "time offset is likely off (or --threshold too low)",
        )


def resolve_fps(fps: float | None, frame_times: torch.Tensor | None) -> float | None:
    """The frame rate to use: ``fps``, or None when ``frame_times`` are given.

    Raises ValueError when neither is: detections without timestamps need the rate.
    """
    if fps is None and frame_times is None:
        raise ValueError(
            "fps is required (--fps): the keypoint files carry no timestamps, and a "
            "wrong rate silently shifts IMUs and TRC times"
        )
    return fps


def check_scale(bone_lengths: torch.Tensor, skeleton: Skeleton) -> str | None:
    """The message when the median of ``bone_lengths`` ``(J,)`` mm over the skeleton's typical
    lengths is outside :data:`SCALE_RANGE`; None when inside or the skeleton has none."""
    if skeleton.default_lengths is None:
        return None
    typical = skeleton.default_bone_lengths(torch.float64)
    bones = torch.tensor([p >= 0 for p in skeleton.parents]) & (typical > 0)
    ratio = (bone_lengths.to(torch.float64)[bones] / typical[bones]).nanmedian()
    if not bool(torch.isfinite(ratio)) or SCALE_RANGE[0] <= float(ratio) <= SCALE_RANGE[1]:
        return None
    return (
        f"the subject's bones are {float(ratio):.3g} times a typical adult's: the rig's "
        "translations (or the bone lengths given) are likely in another unit than read (mm for "
        'the bone lengths; for the rig, translation_unit = "m" or "mm" in its file)'
    )
