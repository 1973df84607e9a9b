"""The exports of a :class:`~fusepose.capture.result.CaptureResult` beyond poses: joint
rotations and angles (NPZ arrays, an OpenSim ``.mot``), a BVH of the fused skeleton and the HTML
viewer. Each file is written atomically.

- :func:`rotation_arrays`: ``local_rotations``, ``global_rotations`` ``(T, J, 4)`` xyzw and
  ``joint_angles`` ``(T, J, 3)`` rad (intrinsic XYZ, :mod:`fusepose.capture.angles`) of the fused
  pose, for ``capture.npz``: each bone along its fused direction, and an IMU bone (with a reading)
  turned about its own axis as its IMU is (the twist positions cannot show). The ``.mot`` and the
  BVH carry the same rotations.
- ``mot``: ``<stem>_angles.mot``, time (s), the root position (m, world axes) and each bone's
  XYZ angles in degrees.
- ``mot`` also ``<stem>_opensim.mot`` for a ``totalcapture16`` capture: the coordinates of
  OpenSim's full-body model (Rajagopal 2015; names, axes, signs and the rest-pose difference in
  :mod:`fusepose.capture.opensim`), degrees, ``pelvis_t*`` in metres.
- ``bvh``: ``<stem>_fused.bvh`` (:func:`fusepose.io.bvh_write.write_bvh`, Y up, ``bvh_unit``).
- ``html``: ``<stem>_viewer.html`` (:func:`fusepose.viz.viewer.write_viewer`).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import torch

from fusepose.capture.angles import EULER_ORDER, angle_table, mot_columns
from fusepose.capture.opensim import maps_skeleton, opensim_coordinates
from fusepose.io.bvh_write import write_bvh
from fusepose.io.mot import write_mot
from fusepose.viz.viewer import write_viewer

if TYPE_CHECKING:
    from fusepose.capture.result import CaptureResult

#: The formats :func:`write_outputs` writes.
OUTPUT_FORMATS = ("mot", "bvh", "html")


def rotation_arrays(result: CaptureResult) -> dict[str, torch.Tensor | str]:
    """The fused pose's rotations and angles (module docstring), for the NPZ/JSON exports."""
    table = angle_table(result.fused, result.rest_pose, result.skeleton, *_imus(result))
    return {**table, "joint_angles_order": f"intrinsic {EULER_ORDER}, radians"}


def _imus(result: CaptureResult) -> tuple[torch.Tensor | None, tuple[int, ...]]:
    """The IMU readings whose twist the exported rotations carry (none without a fusion):
    filtered as the output was (``twist_rotations``), else as read."""
    if result.method == "none" or result.imu_rotations is None:
        return None, ()
    twist = result.imu_rotations if result.twist_rotations is None else result.twist_rotations
    return twist, tuple(result.imu_joints)


def imu_replaced_joints(result: CaptureResult) -> torch.Tensor:
    """``(T, J)`` bool: the bones (by owning joint) the fusion took from an IMU."""
    T, J = result.fused.shape[:2]
    out = torch.zeros(T, J, dtype=torch.bool)
    if result.replaced is not None and result.imu_joints:
        out[:, list(result.imu_joints)] = result.replaced.detach().cpu().to(torch.bool)
    return out


def write_outputs(
    result: CaptureResult,
    out_dir: str | Path,
    formats: Sequence[str],
    fps: float,
    stem: str = "capture",
    bvh_unit: str = "cm",
) -> dict[str, Path]:
    """Write the ``formats`` of :data:`OUTPUT_FORMATS` among ``formats`` into ``out_dir``;
    returns ``{kind: path}``."""
    out = Path(out_dir)
    written: dict[str, Path] = {}
    skel = result.skeleton
    cache: list[torch.Tensor] = []

    def rotations() -> torch.Tensor:  # the bones' world rotations, for the .mot and the BVH
        if not cache:
            table = angle_table(result.fused, result.rest_pose, skel, *_imus(result))
            cache.append(table["global_rotations"])
        return cache[0]

    if "mot" in formats:
        names, values = mot_columns(result.fused, result.rest_pose, skel, *_imus(result))
        root = skel.names[skel.root]
        written["mot"] = write_mot(
            out / f"{stem}_angles.mot",
            result.times,
            names,
            values,
            name=f"{stem}_angles",
            comments=[
                f"fusepose joint angles: {root}_tx/ty/tz the root position in metres "
                "(world axes of the camera calibration); <joint>_x/_y/_z the "
                f"intrinsic {EULER_ORDER} Euler angles in degrees of each bone's local "
                "rotation L_j (rest T-pose axes: x right, y forward, z up)"
            ],
        )
    if "mot" in formats and maps_skeleton(skel):
        names, values = opensim_coordinates(
            rotations(), result.fused[:, skel.root], result.rest_pose, skel
        )
        written["mot_opensim"] = write_mot(
            out / f"{stem}_opensim.mot",
            result.times,
            names,
            values,
            name=f"{stem}_opensim",
            comments=[
                "fusepose: coordinates of OpenSim's full-body model (Rajagopal 2015), degrees; "
                "pelvis_tx/ty/tz in metres; OpenSim axes X forward, Y up, Z right; 0 is the "
                "model's default pose (the capture's T-pose is arm_add = -90)"
            ],
        )
    if "bvh" in formats:
        written["bvh"] = write_bvh(
            out / f"{stem}_fused.bvh",
            result.fused,
            result.rest_pose,
            skel,
            fps,
            global_rotations=rotations(),
            unit=bvh_unit,
        )
    if "html" in formats:
        written["html"] = write_viewer(
            out / f"{stem}_viewer.html",
            result.triangulated,
            result.fused,
            skel,
            result.frames,
            fps,
            imu_replaced_joints(result),
            title=f"{stem}: {result.method}",
        )
    return written
