"""A capture in one self-contained, offline HTML file: both skeletons, playable and orbitable.

:func:`write_viewer` fills the template ``viewer.html`` (package data) with the capture as JSON:
no network fetch, no library; the page draws with a 2D canvas and its own perspective projection.
It has play/pause (and space), a timeline slider, orbit (drag) and zoom (wheel), the triangulated
skeleton under the fused one, the bones the IMUs replaced drawn in red and the frames where any
did marked on a timeline strip (frames without a fused joint are marked grey below it);
``viewer.html#frame=N`` opens at frame number ``N``. The page
sets ``document.title`` to ``ERROR: ...`` on any script error and ``body[data-status]`` to
``"ok"`` once drawn (what the headless-browser test reads).
"""

from __future__ import annotations

import json
from importlib.resources import files
from os import PathLike
from pathlib import Path

import numpy as np
import torch

from fusepose.io.atomic import atomic_write_text
from fusepose.io.text import array_json
from fusepose.skeleton import Skeleton

_PLACEHOLDER = "/*FUSEPOSE_DATA*/"


def _points(poses: torch.Tensor) -> str:
    """``(T, J, 3)`` -> JSON text of nested lists rounded to 0.1 mm, ``null`` for a joint with
    a missing coordinate."""
    p = poses.detach().to(torch.float64).cpu().numpy().copy()
    p[~np.isfinite(p).all(-1)] = np.nan
    return array_json(p, decimals=1).replace("[null,null,null]", "null")


def viewer_html(
    triangulated: torch.Tensor,
    fused: torch.Tensor,
    skeleton: Skeleton,
    frames: torch.Tensor,
    fps: float,
    imu_replaced: torch.Tensor | None = None,
    title: str = "fusepose capture",
) -> str:
    """The viewer page as text (see :func:`write_viewer` for the arguments)."""
    T, J = fused.shape[:2]
    if triangulated.shape != fused.shape or fused.shape[1:] != (skeleton.num_joints, 3):
        raise ValueError(
            f"triangulated and fused must both be (T, {skeleton.num_joints}, 3), got "
            f"{tuple(triangulated.shape)} and {tuple(fused.shape)}"
        )
    if frames.shape != (T,):
        raise ValueError(f"frames must be ({T},), got {tuple(frames.shape)}")
    if not fps > 0:
        raise ValueError(f"fps must be > 0, got {fps}")
    if imu_replaced is None:
        imu_replaced = torch.zeros(T, J, dtype=torch.bool)
    if imu_replaced.shape != (T, J):
        raise ValueError(f"imu_replaced must be ({T}, {J}), got {tuple(imu_replaced.shape)}")
    bones = imu_replaced.detach().cpu().to(torch.bool)
    data = {
        "title": title,
        "names": list(skeleton.names),
        "parents": list(skeleton.parents),
        "frames": [int(f) for f in frames.tolist()],
        "fps": float(fps),
        "triangulated": "__fusepose_triangulated__",
        "fused": "__fusepose_fused__",
        "imu_bones": bones.to(torch.uint8).tolist(),
        "imu_frames": bones.any(-1).to(torch.uint8).tolist(),
    }
    text = json.dumps(data, separators=(",", ":")).replace("</", "<\\/")
    for key, poses in (("triangulated", triangulated), ("fused", fused)):  # numbers: no escape
        head, _, tail = text.rpartition(f'"__fusepose_{key}__"')
        text = head + _points(poses) + tail
    template = files("fusepose.viz").joinpath("viewer.html").read_text(encoding="utf-8")
    return template.replace(_PLACEHOLDER, text)


def write_viewer(
    path: str | PathLike[str],
    triangulated: torch.Tensor,
    fused: torch.Tensor,
    skeleton: Skeleton,
    frames: torch.Tensor,
    fps: float,
    imu_replaced: torch.Tensor | None = None,
    title: str = "fusepose capture",
) -> Path:
    """Write the viewer of a capture (atomically).

    Args:
        triangulated, fused: ``(T, J, 3)`` world mm (z up), NaN where missing.
        skeleton: the ``J``-joint tree.
        frames: ``(T,)`` frame numbers; ``fps`` the playback rate.
        imu_replaced: ``(T, J)`` bool, the bones (by owning joint) taken from an IMU.
        title: shown in the legend.
    """
    return atomic_write_text(
        path, viewer_html(triangulated, fused, skeleton, frames, fps, imu_replaced, title)
    )
