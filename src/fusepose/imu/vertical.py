"""The vertical from the IMUs: where gravity points in the cameras' world.

Each sensor's reference frame has its z axis along gravity (up), whatever its heading: that is
what an AHRS gives. :func:`~fusepose.imu.calibrate_from_vision` with ``heading_only=True`` (the
default) therefore assumes the world's z is up too. Fitted with a full rotation instead, each
sensor's ``q_ref`` maps its reference's z to the vertical as the world sees it, and the sensors
agree on it to a few tenths of a degree where the cameras see the limbs move: a far better up
than any the poses alone give (a subject leans; the legs' mean direction is degrees off). The
vertical is the mean of the sensors' (one sensor more than :data:`OUTLIER_DEG` from the others'
median left out), fitted on at most ``max_frames`` frames spread over the capture.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch

from fusepose.imu.vision_calibration import calibrate_from_vision
from fusepose.rotations import quat_apply, vector_angle
from fusepose.skeleton import Skeleton

#: A sensor whose vertical is further than this (deg) from the sensors' median is left out.
OUTLIER_DEG = 5.0


def vertical_from_vision(
    q_sensor: torch.Tensor,
    pose_vis: torch.Tensor,
    imu_joints: Sequence[int | str],
    rest_pose: torch.Tensor,
    skeleton: Skeleton,
    max_frames: int = 2000,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The world's up direction according to the IMUs (module docstring).

    Args:
        q_sensor: ``(T, K, 4)`` xyzw raw orientations on the camera frames (NaN: missing), each
            in its sensor's reference frame (z up).
        pose_vis: ``(T, J, 3)`` mm triangulated poses in the world to find the up of.
        imu_joints, rest_pose, skeleton: as :func:`~fusepose.imu.calibrate_from_vision`.
        max_frames: frames the full-rotation fit takes, evenly spread (all if fewer).

    Returns:
        ``(3,)`` the unit up vector (float64) and ``(K,)`` each sensor's angle from it, deg
        (NaN for a sensor left out).
    """
    T = pose_vis.shape[0]
    valid = torch.zeros(T, dtype=torch.bool)
    valid[torch.linspace(0, T - 1, min(T, max_frames)).round().long()] = True
    cal = calibrate_from_vision(
        q_sensor, pose_vis, imu_joints, rest_pose, skeleton, heading_only=False, valid=valid
    )
    z = torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64)
    ups = quat_apply(cal.q_ref.to(torch.float64), z.expand(cal.q_ref.shape[0], 3))
    ups = ups / ups.norm(dim=-1, keepdim=True)
    ok = torch.isfinite(ups).all(-1)
    if not bool(ok.any()):
        raise ValueError("no sensor could be calibrated: the IMUs give no vertical")
    median = ups[ok].median(0).values
    median = median / median.norm()
    near = ok & (ups @ median > math.cos(math.radians(OUTLIER_DEG)))
    if not bool(near.any()):
        near = ok
    up = ups[near].mean(0)
    up = up / up.norm()
    angles = torch.rad2deg(vector_angle(ups, up.expand_as(ups)))
    return up, torch.where(near, angles, torch.nan)
