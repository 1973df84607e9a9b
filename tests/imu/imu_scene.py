"""A synthetic studio capture for the IMU self-calibration tests: motion filmed by the studio rig
at 60 fps and worn as an IMU suit sampled at 120 Hz on its own clock, started ``offset`` s earlier.

The suit has random strap angles (uniform ``q_bone``) and a random heading per sensor (no tilt),
1 degree of reading noise and 1 degree per minute of heading drift.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from fusepose.cameras import stack_projections
from fusepose.data.motion import MotionSequence
from fusepose.data.synthetic.detections import simulate_detections
from fusepose.data.synthetic.imu_sim import ImuRecording, ImuSuitConfig, simulate_imus
from fusepose.data.synthetic.motion import generate_sequence, make_subjects
from fusepose.data.synthetic.rig import studio_rig
from fusepose.triangulation import triangulate

FPS, IMU_RATE, FINE = 60.0, 120.0, 240.0


@dataclass
class Scene:
    motion: MotionSequence  # ground truth on the camera frames
    pose_vis: torch.Tensor  # (T, J, 3) triangulated
    imu: ImuRecording  # on the IMU's 120 Hz samples
    imu_times: torch.Tensor  # (N,) IMU clock, s
    frame_times: torch.Tensor  # (T,) camera clock, s
    offset: float  # IMU clock minus camera clock


def make_scene(kind: str = "freestyle", seconds: float = 30.0, seed: int = 0) -> Scene:
    g = torch.Generator().manual_seed(seed)
    subject = make_subjects(1, seed=seed)[0]
    n = int((seconds + 1.6) * FINE)
    fine = generate_sequence(kind, subject, n, FINE, seed, torch.float64)
    step = int(FINE / IMU_RATE)
    worn = fine.slice(step=step)
    imu = simulate_imus(worn, "limbs8", ImuSuitConfig(ref_tilt_deg=0.0), seed)
    start = int(torch.randint(0, int(1.5 * FINE), (), generator=g))
    cam = fine.slice(start, start + int(seconds * FINE), int(FINE / FPS))
    cameras = studio_rig(seed=seed)
    det = simulate_detections(cam.positions, cam.skeleton, cameras, seed=seed, fps=FPS)
    uv = torch.stack([c.undistort_points(det.points[:, v]) for v, c in enumerate(cameras)], 1)
    vis = triangulate(uv, stack_projections(cameras).to(uv), det.confidences)
    T = cam.num_frames
    return Scene(
        cam,
        vis,
        imu,
        torch.arange(worn.num_frames, dtype=torch.float64) / IMU_RATE,
        torch.arange(T, dtype=torch.float64) / FPS,
        start / FINE,
    )


def swap_left_right(pose: torch.Tensor, skeleton, fraction: float, seed: int) -> torch.Tensor:
    """``pose`` with the left and right joints exchanged in ``fraction`` of the frames."""
    g = torch.Generator().manual_seed(seed)
    bad = torch.rand(pose.shape[0], generator=g) < fraction
    perm = list(range(skeleton.num_joints))
    for a, b in skeleton.bone_pairs:
        perm[a], perm[b] = b, a
    out = pose.clone()
    out[bad] = pose[bad][:, perm]
    return out
