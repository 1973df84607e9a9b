"""Fixtures of the IMU tests: one synthetic studio capture (built once) and its corrupted copy."""

from __future__ import annotations

import pytest

from fusepose.data.synthetic.imu_capture import UnsyncedCapture, swap_left_right, unsynced_capture


@pytest.fixture(scope="session")
def studio_scene() -> UnsyncedCapture:
    """30 s of freestyle motion, 60 fps cameras, a 120 Hz suit started up to 1.5 s earlier."""
    return unsynced_capture("freestyle", seconds=30.0, seed=0)


@pytest.fixture(scope="session", params=[0.0, 0.2], ids=["clean", "swaps20"])
def vision(request, studio_scene: UnsyncedCapture):
    """``(fraction, pose_vis)``: the triangulated poses, and with 20 % of the frames swapped."""
    fraction = request.param
    pose = studio_scene.pose_vis
    if fraction:
        pose = swap_left_right(pose, studio_scene.motion.skeleton, fraction, seed=1)
    return fraction, pose
