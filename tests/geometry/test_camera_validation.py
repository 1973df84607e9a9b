"""Cameras are validated when a rig is read: a non-orthonormal R, NaN/inf in R, t or K and a
degenerate K are refused with an error naming the file, the line and the camera."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import torch

from fusepose.geometry.cameras import Camera, camera_problems, validate_camera
from fusepose.io.rigs import RigFormatError, read_toml_rig, read_totalcapture_rig

TOML = """\
[cam_1]
name = "left"
size = [ 1920, 1080]
matrix = [ [ 1500.0, 0.0, 960.0], [ 0.0, 1500.0, 540.0], [ 0.0, 0.0, 1.0]]
distortions = [ -0.01, 0.002, 1e-05, -2e-05]
rotation = [ 0.1, 0.2, 0.3]
translation = [ 0.3, 0.9, 2.9]

[cam_2]
name = "right"
size = [ 1920, 1080]
matrix = [ [ 1500.0, 0.0, 960.0], [ 0.0, 1500.0, 540.0], [ 0.0, 0.0, 1.0]]
distortions = [ 0.0, 0.0, 0.0, 0.0]
rotation = [ 0.0, 0.0, 0.0]
translation = [ 0.0, 0.0, 3.0]
"""

CAL = """\
2 1
0 1079 0 1919
1080.5 1081.5 960.2 540.3
-0.21
1 0 0
0 1 0
0 0 1
0.1 -0.2 4.5
0 1079 0 1919
1000 1000 950 530
0.05
0 0 -1
0 1 0
1 0 0
0 0 5
"""


@pytest.mark.parametrize(
    "old, new, line, message",
    [
        ("rotation = [ 0.0, 0.0, 0.0]", "rotation = [ nan, 0.0, 0.0]", 14, "rotation.*not finite"),
        (
            "translation = [ 0.0, 0.0, 3.0]",
            "translation = [ 0.0, inf, 3.0]",
            15,
            "translation.*not finite",
        ),
        (
            "matrix = [ [ 1500.0, 0.0, 960.0], [ 0.0, 1500.0, 540.0], [ 0.0, 0.0, 1.0]]\n"
            "distortions = [ 0.0,",
            "matrix = [ [ 0.0, 0.0, 0.0], [ 0.0, 0.0, 0.0], [ 0.0, 0.0, 0.0]]\n"
            "distortions = [ 0.0,",
            12,
            "matrix.*focal",
        ),
        (
            "[ 0.0, 1500.0, 540.0], [ 0.0, 0.0, 1.0]]\ndistortions = [ 0.0,",
            "[ 0.0, 1500.0, 540.0], [ 0.0, 0.0, -inf]]\ndistortions = [ 0.0,",
            12,
            "matrix.*not finite",
        ),
        (
            "distortions = [ 0.0, 0.0, 0.0, 0.0]",
            "distortions = [ nan, 0.0, 0.0, 0.0]",
            13,
            "distortions.*not finite",
        ),
    ],
)
def test_toml_camera_problems_name_file_line_and_camera(
    tmp_path: Path, old, new, line, message
) -> None:
    assert old in TOML
    path = tmp_path / "calib.toml"
    path.write_text(TOML.replace(old, new))
    with pytest.raises(RigFormatError, match=rf"calib\.toml:{line}: camera 'right'.*{message}"):
        read_toml_rig(path)


@pytest.mark.parametrize(
    "old, new, line, message",
    [
        ("0 0 -1\n0 1 0\n1 0 0", "0 0 -1\n0 1 0\n1 0 0.5", 12, "not a rotation"),
        ("0 0 -1\n0 1 0\n1 0 0", "0 0 -1\n0 1 0\n-1 0 0", 12, "not a rotation.*determinant"),
        ("0 0 -1\n0 1 0\n1 0 0", "0 0 -1\n0 nan 0\n1 0 0", 13, "rotation.*not finite"),
        ("0 0 5\n", "0 inf 5\n", 15, "translation.*not finite"),
        ("1000 1000 950 530", "0 0 0 0", 10, "focal"),
        ("1000 1000 950 530", "1000 nan 950 530", 10, "not finite"),
    ],
)
def test_cal_camera_problems_name_file_line_and_camera(
    tmp_path: Path, old, new, line, message
) -> None:
    assert old in CAL
    path = tmp_path / "calibration.cal"
    path.write_text(CAL.replace(old, new))
    with pytest.raises(RigFormatError, match=rf"calibration\.cal:{line}: camera 'cam2'.*{message}"):
        read_totalcapture_rig(path)


def test_good_rigs_still_read(tmp_path: Path) -> None:
    (tmp_path / "a.toml").write_text(TOML)
    (tmp_path / "a.cal").write_text(CAL)
    assert len(read_toml_rig(tmp_path / "a.toml")) == len(read_totalcapture_rig(tmp_path / "a.cal"))


def test_camera_problems_of_an_api_camera() -> None:
    K = torch.tensor([[1000.0, 0, 500], [0, 1000, 400], [0, 0, 1]], dtype=torch.float64)
    good = Camera(K=K, R=torch.eye(3, dtype=torch.float64), t=torch.zeros(3, dtype=torch.float64))
    assert camera_problems(good) == []
    validate_camera(good)
    R = torch.eye(3, dtype=torch.float64)
    R[0, 1] = 1e-3  # within float32 rounding of a real rig? no: 1e-3 is a wrong rotation
    bad = Camera(K=K, R=R, t=torch.tensor([0.0, math.inf, 0.0], dtype=torch.float64), name="c")
    problems = camera_problems(bad)
    assert [p.split(":")[0] for p in problems] == ["R", "t"]
    with pytest.raises(ValueError, match="camera 'c'.*R.*not a rotation"):
        validate_camera(bad)
