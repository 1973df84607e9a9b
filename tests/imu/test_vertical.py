"""``fusepose.imu.vertical.vertical_from_vision``: the world's up from the IMUs, on the studio
capture (realistic detections) seen in a world whose z is
4.5 deg off gravity, clean and with 20 % left/right swaps. Run with ``-s`` for the figures."""

from __future__ import annotations

import math

import roma
import torch

from fusepose.imu import resample_orientations
from fusepose.imu.vertical import vertical_from_vision
from fusepose.rotations import vector_angle

Z = torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64)


def _deg(a: torch.Tensor, b: torch.Tensor) -> float:
    return math.degrees(float(vector_angle(a, b)))


def test_the_imus_vertical_in_a_tilted_world(studio_scene, vision) -> None:
    s, (fraction, pose) = studio_scene, vision
    q = resample_orientations(s.imu_times, s.imu.q_sensor, s.frame_times + s.offset)
    tilt = roma.rotvec_to_rotmat(torch.tensor([0.07, -0.04, 0.3], dtype=torch.float64))
    up, spread = vertical_from_vision(
        q, pose.double() @ tilt.T, s.imu.joints, s.motion.rest_pose(), s.motion.skeleton
    )
    truth = tilt @ Z
    print(
        f"\nswaps {fraction:.0%}: world z {_deg(truth, Z):.2f} deg off gravity; the IMUs' vertical "
        f"{_deg(up, truth):.2f} deg from it; each sensor's from the mean "
        f"{[round(float(a), 2) for a in spread]}"
    )
    assert _deg(up, truth) < 0.5
    assert bool(torch.isfinite(spread).all()) and float(spread.max()) < 2.0
