"""A synthetic capture whose IMUs know nothing: studio cameras at 60 fps and a 120 Hz IMU suit on
its own clock, started up to 1.5 s before the cameras, with random strap angles (uniform
``q_bone``) and a random heading per sensor (no tilt), 1 degree of reading noise and 1 degree per
minute of heading drift (:func:`fusepose.data.synthetic.imu_sim.simulate_imus`): the input of
:func:`fusepose.imu.estimate_time_offset` and :func:`fusepose.imu.calibrate_from_vision`.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from fusepose.data.motion import MotionSequence
from fusepose.data.synthetic.detections import simulate_detections
from fusepose.data.synthetic.imu_sim import ImuRecording, ImuSuitConfig, simulate_imus
from fusepose.data.synthetic.procedural import generate_sequence, make_subjects
from fusepose.data.synthetic.rig import studio_rig
from fusepose.geometry.cameras import stack_projections
from fusepose.geometry.triangulation import triangulate
from fusepose.skeleton import Skeleton

CAMERA_FPS, IMU_RATE, _FINE = 60.0, 120.0, 240.0


@dataclass
class UnsyncedCapture:
    """Attributes: ``motion`` the ground truth on the camera frames, ``pose_vis`` ``(T, J, 3)``
    triangulated from studio detections, ``imu`` the suit on its 120 Hz samples (``true_q_ref``,
    ``true_q_bone``), ``imu_times`` ``(N,)`` and ``frame_times`` ``(T,)`` on each clock (s),
    ``offset`` the IMU clock minus the camera clock (s, a multiple of 1/240)."""

    motion: MotionSequence
    pose_vis: torch.Tensor
    imu: ImuRecording
    imu_times: torch.Tensor
    frame_times: torch.Tensor
    offset: float


def unsynced_capture(
    kind: str = "freestyle", seconds: float = 30.0, seed: int = 0, imus: str = "limbs8"
) -> UnsyncedCapture:
    """``seconds`` of ``kind`` motion (module docstring); everything random is drawn from
    ``seed``."""
    g = torch.Generator().manual_seed(seed)
    subject = make_subjects(1, seed=seed)[0]
    fine = generate_sequence(
        kind, subject, int((seconds + 1.6) * _FINE), _FINE, seed, torch.float64
    )
    worn = fine.slice(step=int(_FINE / IMU_RATE))
    imu = simulate_imus(worn, imus, ImuSuitConfig(ref_tilt_deg=0.0), seed)
    start = int(torch.randint(0, int(1.5 * _FINE), (), generator=g))
    cam = fine.slice(start, start + int(seconds * _FINE), int(_FINE / CAMERA_FPS))
    cameras = studio_rig(seed=seed)
    det = simulate_detections(cam.positions, cam.skeleton, cameras, seed=seed, fps=CAMERA_FPS)
    uv = torch.stack([c.undistort_points(det.points[:, v]) for v, c in enumerate(cameras)], 1)
    vis = triangulate(uv, stack_projections(cameras).to(uv), det.confidences)
    return UnsyncedCapture(
        cam,
        vis,
        imu,
        torch.arange(worn.num_frames, dtype=torch.float64) / IMU_RATE,
        torch.arange(cam.num_frames, dtype=torch.float64) / CAMERA_FPS,
        start / _FINE,
    )


def swap_left_right(
    pose: torch.Tensor, skeleton: Skeleton, fraction: float, seed: int
) -> torch.Tensor:
    """``pose`` ``(T, J, 3)`` with every left and right joint exchanged in ``fraction`` of the
    frames (drawn from ``seed``): a detector's left/right confusion that survived triangulation."""
    g = torch.Generator().manual_seed(seed)
    bad = torch.rand(pose.shape[0], generator=g) < fraction
    perm = list(range(skeleton.num_joints))
    for a, b in skeleton.bone_pairs:
        perm[a], perm[b] = b, a
    out = pose.clone()
    out[bad] = pose[bad][:, perm]
    return out
