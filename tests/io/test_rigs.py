"""Rig readers and writer: units converted once, round trips, errors naming file and line."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import roma
import torch

from fusepose import Camera
from fusepose.io.rigs import (
    RigFormatError,
    camera_from_h36m,
    cameras_from_h36m,
    read_toml_rig,
    read_totalcapture_rig,
    write_toml_rig,
)

F64 = torch.float64

POSE2SIM_TOML = """\
# written by hand in the Pose2Sim layout
[cam_1]
name = "left"
size = [ 1088.0, 1920.0]
matrix = [ [ 1681.2, 0.0, 533.0], [ 0.0, 1681.1, 948.1], [ 0.0, 0.0, 1.0]]
distortions = [ -0.01, 0.002, 1e-05, -2e-05]
rotation = [ 1.688, 1.048, -0.42]
translation = [ 0.321, 0.956, 2.891]
fisheye = false

[cam_2]
name = "right"
size = [ 1920, 1080 ]
matrix = [
  [ 1500.0, 0.0, 960.0 ],  # multi-line array with a comment
  [ 0.0, 1500.0, 540.0 ],
  [ 0.0, 0.0, 1.0 ],
]
distortions = [ -0.1, 0.01, 0.0, 0.0, 0.001 ]
rotation = [ 0.0, 0.0, 0.0 ]
translation = [ 0.0, 0.0, 3.0 ]
fisheye = false

[metadata]
adjusted = false
error = 0.0
"""


def write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_read_pose2sim_toml(tmp_path: Path) -> None:
    cams = read_toml_rig(write(tmp_path, "calib.toml", POSE2SIM_TOML))
    assert [c.name for c in cams] == ["left", "right"]
    a, b = cams
    assert a.image_size == (1088, 1920) and b.image_size == (1920, 1080)
    assert torch.allclose(a.t, torch.tensor([321.0, 956.0, 2891.0], dtype=F64))  # metres -> mm
    rotvec = torch.tensor([1.688, 1.048, -0.42], dtype=F64)
    assert torch.allclose(a.R, roma.rotvec_to_rotmat(rotvec))
    assert torch.allclose(a.dist, torch.tensor([-0.01, 0.002, 1e-5, -2e-5, 0.0], dtype=F64))
    assert b.dist[4] == 0.001 and b.K[0, 2] == 960.0
    assert torch.allclose(b.center, torch.tensor([0.0, 0.0, -3000.0], dtype=F64))


def test_toml_round_trip(tmp_path: Path) -> None:
    gen = torch.Generator().manual_seed(0)
    cams = []
    for i in range(3):
        R = roma.rotvec_to_rotmat(torch.randn(3, generator=gen, dtype=F64))
        K = torch.tensor([[1000.0 + i, 0, 500], [0, 1001.0, 400], [0, 0, 1]], dtype=F64)
        dist = torch.randn(5, generator=gen, dtype=F64) * 0.01 * (i > 0)
        cams.append(
            Camera(
                K,
                R,
                1000 * torch.randn(3, generator=gen, dtype=F64),
                dist,
                (1000, 800),
                f'cam "{i}"',
            )
        )
    path = tmp_path / "rig.toml"
    write_toml_rig(cams, path)
    back = read_toml_rig(path)
    for c, d in zip(cams, back, strict=True):
        assert d.name == c.name and d.image_size == c.image_size
        for key in ("K", "R", "t", "dist"):
            assert torch.allclose(getattr(c, key), getattr(d, key), rtol=0, atol=1e-9), key
    text = path.read_text()
    assert "translation = [" in text and "[metadata]" in text
    t_line = next(line for line in text.splitlines() if line.startswith("translation"))
    assert float(t_line.split("[")[1].split(",")[0]) == pytest.approx(float(cams[0].t[0]) / 1000)


@pytest.mark.parametrize(
    "broken,line,message",
    [
        ("matrix = [ [ 1.0, 0.0], [0.0, 1.0]]", 5, "matrix"),
        (
            "matrix = [ [ 1681.2, 0.0, 533.0], [ 0.0, 1681.1, 948.1], [ 0.0, 0.0, 1.0]",
            6,
            "Unclosed",
        ),
        ("matrix == 3", 5, "Invalid value"),
        ("[cam_1", 2, "Expected ']'"),
        (
            "matrix = [ [ 1681.2, 0.0, 533.0], [ 0.0, 1681.1, 948.1], [ 0.0, 0.0, oops]]",
            5,
            "Invalid",
        ),
        ("fisheye = false\nfisheye2 = 1 2", 10, "Expected newline"),
    ],
)
def test_malformed_toml_names_file_and_line(
    tmp_path: Path, broken: str, line: int, message: str
) -> None:
    lines = POSE2SIM_TOML.splitlines()
    key = broken.split("=")[0].strip()
    idx = next(i for i, text in enumerate(lines) if text.startswith(key))
    lines[idx] = broken
    path = write(tmp_path, "bad.toml", "\n".join(lines))
    with pytest.raises(RigFormatError, match=message) as info:
        read_toml_rig(path)
    assert f"bad.toml:{line}:" in str(info.value)


def test_fisheye_camera_reads_and_round_trips(tmp_path: Path) -> None:
    text = POSE2SIM_TOML.replace("fisheye = false", "fisheye = true", 1)  # aniposelib's GoPro
    left, right = read_toml_rig(write(tmp_path, "fish.toml", text))
    assert left.fisheye and left.distortion_model == "fisheye" and not right.fisheye
    assert left.dist.tolist() == [-0.01, 0.002, 1e-05, -2e-05, 0.0]
    again = read_toml_rig(
        write_toml_rig([left, right], tmp_path / "again.toml") or tmp_path / "again.toml"
    )
    assert again[0].fisheye and not again[1].fisheye
    assert torch.equal(again[0].dist, left.dist) and torch.equal(again[1].dist, right.dist)


def test_missing_key_and_fisheye_name_the_table_line(tmp_path: Path) -> None:
    text = POSE2SIM_TOML.replace("rotation = [ 0.0, 0.0, 0.0 ]\n", "")
    with pytest.raises(RigFormatError, match=r"bad.toml:11: .*'rotation'"):
        read_toml_rig(write(tmp_path, "bad.toml", text))
    text = POSE2SIM_TOML.replace("fisheye = false", 'fisheye = "yes"', 1)
    with pytest.raises(RigFormatError, match=r"fish.toml:9: .*'fisheye' must be true or false"):
        read_toml_rig(write(tmp_path, "fish.toml", text))
    text = POSE2SIM_TOML.replace("fisheye = false", "fisheye = true")  # cam_2 has 5 values
    with pytest.raises(RigFormatError, match=r"fish.toml:19: .*'distortions'.*\[0, 4\]"):
        read_toml_rig(write(tmp_path, "fish.toml", text))
    with pytest.raises(RigFormatError, match="no camera"):
        read_toml_rig(write(tmp_path, "empty.toml", "[metadata]\nerror = 0.0\n"))


TOTALCAPTURE_CAL = """\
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


def test_read_totalcapture_calibration(tmp_path: Path) -> None:
    cams = read_totalcapture_rig(write(tmp_path, "calibration.cal", TOTALCAPTURE_CAL))
    assert len(cams) == 2
    a, b = cams
    assert a.image_size == (1920, 1080)
    assert torch.allclose(
        a.K, torch.tensor([[1080.5, 0, 960.2], [0, 1081.5, 540.3], [0, 0, 1]], dtype=F64)
    )
    assert torch.allclose(a.t, torch.tensor([100.0, -200.0, 4500.0], dtype=F64))  # m -> mm
    assert a.distortion_model == "radial1" and a.dist[0] == -0.21
    assert torch.equal(b.R, torch.tensor([[0, 0, -1], [0, 1, 0], [1, 0, 0]], dtype=F64))
    X = torch.tensor([[0.0, 0.0, 0.0]], dtype=F64)  # x_cam = R x + t: the origin sits at t
    assert torch.allclose(b.world_to_camera(X), torch.tensor([[0.0, 0.0, 5000.0]], dtype=F64))


@pytest.mark.parametrize(
    "edit,line,message",
    [
        (lambda s: s.replace("1080.5 1081.5 960.2 540.3", "1080.5 1081.5 960.2"), 3, "4 values"),
        (lambda s: s.replace("-0.21", "minus"), 4, "numbers"),
        (lambda s: s.rsplit("0 0 5", 1)[0], 15, "ends"),
        (lambda s: s + "1 2 3\n", 16, "unexpected"),
        (lambda s: s.replace("2 1\n", "2 7\n"), 1, "header"),
    ],
)
def test_malformed_totalcapture_names_line(tmp_path: Path, edit, line: int, message: str) -> None:
    path = write(tmp_path, "calibration.cal", edit(TOTALCAPTURE_CAL))
    with pytest.raises(RigFormatError, match=f"calibration.cal:{line}: .*{message}"):
        read_totalcapture_rig(path)


def h36m_params(seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    R = roma.rotvec_to_rotmat(torch.from_numpy(rng.normal(size=3))).numpy()
    K = np.array([[1145.0, 0, 512.5], [0, 1144.0, 515.4], [0, 0, 1]])
    return {
        "R": R,
        "t": rng.normal(size=(3, 1)) * 1000,
        "K": K,
        "dist": np.array([-0.207, 0.247, -0.0003, -0.0014, -0.0031]),
    }


def test_human36m_parameters() -> None:
    p = h36m_params()
    cam = camera_from_h36m(p, name="54138969")
    assert cam.name == "54138969" and cam.distortion_model == "opencv"
    assert torch.allclose(cam.t, torch.from_numpy(p["t"][:, 0]))  # already mm
    expected = torch.from_numpy(p["K"] @ np.hstack([p["R"], p["t"]]))
    assert torch.allclose(cam.projection_matrix(), expected)
    record = np.zeros(
        (),
        dtype=[("R", "f8", (3, 3)), ("t", "f8", (3, 1)), ("K", "f8", (3, 3)), ("dist", "f8", (5,))],
    )  # the labels file stores numpy records
    for key in ("R", "t", "K", "dist"):
        record[key] = p[key]
    assert torch.allclose(camera_from_h36m(record).K, cam.K)
    cams = cameras_from_h36m({"a": p, "b": h36m_params(1)})
    assert [c.name for c in cams] == ["a", "b"]
    assert len(cameras_from_h36m([p, p])) == 2


def test_human36m_errors_name_the_key() -> None:
    p = h36m_params()
    del p["dist"]
    with pytest.raises(ValueError, match="'dist'"):
        camera_from_h36m(p, name="x")
    p = h36m_params()
    p["K"] = np.eye(2)
    with pytest.raises(ValueError, match=r"'K' must have shape \(3, 3\)"):
        camera_from_h36m(p)
