"""The kinematic pass of :func:`fusepose.capture.fuse_capture`: the constant-length skeleton fit of
the vision pose before fusion (:func:`fitted_vision`), gap filling and the temporal filter after
it, both in kinematic space so that bone lengths are kept (:func:`kinematic_pass`), and the
figures they leave in ``capture.json`` (:func:`quality_report`)."""

from __future__ import annotations

from typing import Any

import torch

from fusepose.capture.filtering import jitter, local_from_global, smooth_kinematic, to_kinematic
from fusepose.capture.fitting import fit_skeleton, fit_skeleton_lengths
from fusepose.capture.gaps import fill_gaps
from fusepose.capture.result import CaptureResult
from fusepose.kinematics import forward_kinematics
from fusepose.skeleton import Skeleton

FITS = ("ik", "lsq", "reprojection")


def fitted_vision(
    vis: torch.Tensor, rest: torch.Tensor, skel: Skeleton, fit: str, fit_lengths: bool
) -> tuple[torch.Tensor, torch.Tensor | None]:
    """The vision pose as the fusion sees it: as triangulated (``"ik"``) or the least-squares
    constant-length fit (``"lsq"``), with the bone lengths fitted too (``fit_lengths``; else
    None: the rest pose's)."""
    if fit == "ik":
        return vis, None
    if fit in ("lsq", "reprojection"):  # the reprojection fit starts from this one
        if fit_lengths:
            return fit_skeleton_lengths(vis, rest, skel, symmetric=True)
        return fit_skeleton(vis, rest, skel), None
    raise ValueError(f"fit must be one of {FITS}, got {fit!r}")


def kinematic_pass(
    result: CaptureResult, fps: float, filter: str, cutoff: float, space: str, max_gap: int
) -> None:
    """Short gaps filled and the temporal filter, both in kinematic space (bone lengths kept)."""
    skel, rest = result.skeleton, result.rest_pose
    before = result.fused
    root, G = to_kinematic(before, rest, skel)
    root, G, _, _ = fill_gaps(root, G, max_gap)
    filled_pose = forward_kinematics(local_from_global(G, skel), rest, skel, root_position=root)
    seen = torch.isfinite(result.triangulated).all(-1)
    result.filled = ~seen & torch.isfinite(filled_pose).all(-1)
    result.unfiltered = filled_pose
    if filter != "none" and space != "positions":  # "positions": filtered before the fit
        if space == "local":
            root, L = smooth_kinematic(root, local_from_global(G, skel), fps, filter, cutoff)
        else:
            root, G = smooth_kinematic(root, G, fps, filter, cutoff)
            L = local_from_global(G, skel)
    else:
        L = local_from_global(G, skel)
    result.fused = forward_kinematics(L, rest, skel, root_position=root)
    result.root_positions, result.local_rotations = root, L


def quality_report(
    result: CaptureResult,
    fit: str,
    filtering: tuple[str, str, float],
    max_gap: int,
    checks_done: dict[str, Any],
) -> dict[str, Any]:
    """The kinematic pass's figures: fit, filter ``(method, space, cutoff)``, jitter
    before/after, frames recovered and filled."""
    filter, space, cutoff = filtering
    out: dict[str, Any] = dict(checks_done)
    out.update(
        {
            "fit": fit,
            "filter": filter,
            "filter_space": space if filter != "none" else None,
            "cutoff_hz": cutoff if filter != "none" else None,
            "max_gap_frames": max_gap,
            "jitter_triangulated_mm": jitter(result.triangulated),
            "jitter_fused_mm": jitter(result.fused),
        }
    )
    if result.root_recovered is not None:
        out["root_recovered_frames"] = result.root_recovered.nonzero()[:, 0].tolist()
    if result.filled is not None:
        out["filled_joints"] = int(result.filled.sum())
        out["filled_frames"] = result.filled.any(-1).nonzero()[:, 0].tolist()
    out["output_complete_fraction"] = float(
        torch.isfinite(result.fused).all(-1).all(-1).float().mean()
    )
    return out
