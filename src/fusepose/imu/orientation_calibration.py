"""IMU offsets from full segment orientations (markers, a reference system):
:func:`calibrate_from_orientations`."""

from __future__ import annotations

import math

import torch

from fusepose._checks import check_last_dims
from fusepose.imu._frames import rotmat
from fusepose.imu.alignment import average_quaternions
from fusepose.imu.calibration import heading_quat
from fusepose.rotations import quat_canonical, quat_conj, quat_mul


def calibrate_from_orientations(
    q_sensor: torch.Tensor, q_world: torch.Tensor, heading_only: bool = True, iterations: int = 30
) -> tuple[torch.Tensor, torch.Tensor]:
    """``q_ref`` and ``q_bone`` ``(K, 4)`` from full segment orientations (markers, a reference
    system), least squares on ``q_world(t) = q_ref (x) q_sensor(t) (x) q_bone^-1`` (Eq. 5).

    Alternates the two closed forms (``q_bone``: the chordal mean of
    ``q_world^-1 q_ref q_sensor``; ``q_ref``: the heading, or the chordal mean, of
    ``q_world q_bone q_sensor^-1``) from 8 starting headings, keeping the best.

    Args:
        q_sensor: ``(T, K, 4)`` xyzw readings in each sensor's reference frame (NaN: missing).
        q_world: ``(T, K, 4)`` the segments' orientations in the world (NaN: missing).
        heading_only: ``q_ref`` a heading about the vertical (gravity shared).
    """
    check_last_dims(q_sensor, "q_sensor", (None, 4))
    if q_world.shape != q_sensor.shape or q_sensor.ndim != 3:
        raise ValueError(
            f"q_sensor and q_world must both be (T, K, 4), got "
            f"{tuple(q_sensor.shape)} and {tuple(q_world.shape)}"
        )
    qs, qw = q_sensor.to(torch.float64), q_world.to(torch.float64)
    ok = torch.isfinite(qs).all(-1) & torch.isfinite(qw).all(-1)
    qs = torch.where(ok[..., None], qs, qs.new_tensor([0.0, 0, 0, 1]))
    qw = torch.where(ok[..., None], qw, qw.new_tensor([0.0, 0, 0, 1]))
    K = qs.shape[1]
    best, best_cost = None, None
    for h in range(8):
        q_ref = heading_quat(torch.full((K,), h * math.pi / 4, dtype=torch.float64))
        for _ in range(iterations):
            per = quat_mul(quat_mul(quat_conj(qw), q_ref), qs)  # q_bone per frame
            q_bone = average_quaternions(torch.where(ok[..., None], per, torch.nan), dim=0)
            est = quat_mul(quat_mul(qw, q_bone), quat_conj(qs))  # q_ref per frame
            if heading_only:
                M = torch.where(ok[..., None, None], rotmat(est), 0.0).sum(0)
                q_ref = heading_quat(torch.atan2(M[:, 1, 0] - M[:, 0, 1], M[:, 0, 0] + M[:, 1, 1]))
            else:
                q_ref = average_quaternions(torch.where(ok[..., None], est, torch.nan), dim=0)
        pred = quat_mul(quat_mul(q_ref, qs), quat_conj(q_bone))
        cost = torch.where(ok, 1.0 - (pred * qw).sum(-1) ** 2, 0.0).sum(0)
        if best is None:
            best, best_cost = (q_ref, q_bone), cost
        else:
            better = cost < best_cost
            best = tuple(
                torch.where(better[:, None], new, old)
                for new, old in zip((q_ref, q_bone), best, strict=True)
            )
            best_cost = torch.minimum(cost, best_cost)
    return quat_canonical(best[0]), quat_canonical(best[1])
