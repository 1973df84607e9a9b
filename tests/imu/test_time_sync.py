"""estimate_time_offset: the clock-rate check and bad input (the offset itself is measured in
test_vision_calibration.py on the studio capture)."""

from __future__ import annotations

import warnings

import pytest
import torch

from fusepose.data.synthetic.imu_capture import CAMERA_FPS, unsynced_capture
from fusepose.imu import ClockDriftWarning, estimate_time_offset
from fusepose.imu.time_sync import bone_angular_speed, sensor_angular_speed
from fusepose.rotations import rotvec_to_quat


def test_a_clock_running_fast_warns(studio_scene) -> None:
    s = studio_scene
    skel, joints = s.motion.skeleton, s.imu.joints
    fast = s.imu_times * (1 + 2000e-6)  # 2000 ppm: 60 ms over the 30 s capture
    with pytest.warns(ClockDriftWarning, match=r"different rates.*ppm"):
        r = estimate_time_offset(
            fast, s.imu.q_sensor, s.frame_times, s.pose_vis, joints, skel, return_details=True
        )
    print(f"\n2000 ppm simulated: {r.rate_ppm:.0f} ppm found, thirds {r.offsets_s}")
    assert 1000 < r.rate_ppm < 3000
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        r0 = estimate_time_offset(
            s.imu_times,
            s.imu.q_sensor,
            s.frame_times,
            s.pose_vis,
            joints,
            skel,
            return_details=True,
            refine=False,
        )
    assert abs(r0.offset_s - s.offset) < 0.1 and 0 < r0.correlation <= 1  # the coarse peak


def test_clocks_at_one_rate_do_not_warn() -> None:
    """Slow acting motion, where the thirds' offsets are least sure: they stay within a frame
    (docs/imu.md; with half a frame and unsmoothed IMU bones this capture warned)."""
    s = unsynced_capture("acting", seconds=30.0, seed=3)
    with warnings.catch_warnings():
        warnings.simplefilter("error", ClockDriftWarning)
        r = estimate_time_offset(
            s.imu_times,
            s.imu.q_sensor,
            s.frame_times,
            s.pose_vis,
            s.imu.joints,
            s.motion.skeleton,
            return_details=True,
        )
    assert abs(r.offset_s - s.offset) * CAMERA_FPS < 0.5
    assert abs(r.offsets_s[1] - r.offsets_s[0]) * CAMERA_FPS < 1.0


def test_angular_speeds_of_a_constant_turn() -> None:
    t = torch.arange(100, dtype=torch.float64) / 100
    q = rotvec_to_quat(t[:, None, None] * torch.tensor([[0.0, 0.0, 2.0]], dtype=torch.float64))
    mid, speed = sensor_angular_speed(t, q, 0.02)
    assert mid.shape == (96,) and torch.allclose(speed, torch.full_like(speed, 2.0), atol=1e-9)


def test_bad_input_is_named(studio_scene) -> None:
    s = studio_scene
    skel, joints = s.motion.skeleton, s.imu.joints
    with pytest.raises(ValueError, match=r"imu_times must be \(N,\)"):
        estimate_time_offset(
            s.imu_times[:-1], s.imu.q_sensor, s.frame_times, s.pose_vis, joints, skel
        )
    with pytest.raises(ValueError, match="at least 20"):
        estimate_time_offset(
            s.imu_times, s.imu.q_sensor, s.frame_times[:5], s.pose_vis[:5], joints, skel
        )
    with pytest.raises(ValueError, match="must increase"):
        estimate_time_offset(
            s.imu_times.flip(0), s.imu.q_sensor, s.frame_times, s.pose_vis, joints, skel
        )
    mid, speed = bone_angular_speed(s.frame_times, s.pose_vis, joints, skel, 1 / 60)
    assert speed.shape == (s.frame_times.numel() - 2, len(joints))
