"""IMU orientation CSV and calibration files (round trips, malformed files),
resampling with gaps."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import torch

from fusepose.capture.imu_files import (
    ImuCalibration,
    read_imu_calibration,
    read_imu_csv,
    resample_orientations,
    write_imu_calibration,
    write_imu_csv,
)
from fusepose.io.errors import FormatError
from fusepose.rotations import quat_geodesic, quat_slerp
from helpers import assert_close, quat_equal_up_to_sign, random_quats

BONES = ("left_forearm", "right_thigh", "lwri")


def test_csv_round_trip_keeps_missing_readings(tmp_path: Path) -> None:
    t = torch.arange(6, dtype=torch.float64) * 0.01 + 3.0
    q = random_quats((6, 3), seed=1)
    q[2, 1] = torch.nan
    q[4] = torch.nan
    path = write_imu_csv(tmp_path / "imu.csv", t, BONES, q)
    assert not list(tmp_path.glob(".*tmp"))  # the atomic writer leaves no temporary behind
    back = read_imu_csv(path)
    assert back.bones == BONES
    assert_close(back.times, t, 0.0, "times")
    ok = torch.isfinite(q).all(-1)
    assert torch.equal(torch.isfinite(back.quaternions).all(-1), ok)
    assert float(quat_equal_up_to_sign(back.quaternions[ok], q[ok]).max()) < 1e-15
    header = path.read_text().splitlines()[0]
    assert header.startswith("time,left_forearm_qx,left_forearm_qy,left_forearm_qz,left_forearm_qw")
    assert ",,,," in path.read_text().splitlines()[3]  # empty cells for the missing reading


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "bad.csv"
    p.write_text(text)
    return p


GOOD = "time,a_qx,a_qy,a_qz,a_qw\n0.0,0,0,0,1\n"


def test_a_last_line_cut_short_is_left_out_with_a_warning(tmp_path: Path) -> None:
    path = write(tmp_path, GOOD + "0.1,0,0,0,1\n0.2,0,0.7")  # the logger killed mid-line
    with pytest.warns(UserWarning, match=r"bad\.csv:4: the last line has 3 of 5 columns"):
        stream = read_imu_csv(path)
    assert stream.times.tolist() == [0.0, 0.1]


@pytest.mark.parametrize(
    "text, where, what",
    [
        ("t,a_qx,a_qy,a_qz,a_qw\n", ":1:1:", "first column must be 'time'"),
        ("# comment\ntime,a_qx,a_qy,a_qw,a_qz\n", ":2:4:", "expected column 'a_qz'"),
        ("time,a_qx,a_qy,a_qz\n", ":1:4:", "4 columns per sensor"),
        (GOOD + "0.1,0,0,0\n0.2,0,0,0,1\n", ":3:5:", "expected 5 columns"),
        (GOOD + "0.1,0,0,x,1\n", ":3:4:", "not a number"),
        (GOOD + "0.1,0,,0,1\n", ":3:3:", "some empty cells"),
        (GOOD + "0.0,0,0,0,1\n", ":3:1:", "does not increase"),
        (GOOD + "0.1,0,0,0,2\n", ":3:2:", "norm 2"),
        (GOOD + "0.1,0,0,0,nan\n", ":3:5:", "not finite"),
    ],
)
def test_malformed_csv_names_file_line_and_column(tmp_path: Path, text, where, what) -> None:
    path = write(tmp_path, text)
    with pytest.raises(FormatError, match=what) as e:
        read_imu_csv(path)
    assert str(e.value).startswith(f"{path}{where}"), str(e.value)


@pytest.mark.parametrize("suffix", [".toml", ".json"])
def test_calibration_round_trip_and_selection(tmp_path: Path, suffix: str) -> None:
    cal = ImuCalibration(BONES, random_quats((3,), 2), random_quats((3,), 3), random_quats((3,), 4))
    back = read_imu_calibration(write_imu_calibration(tmp_path / f"cal{suffix}", cal))
    assert back.bones == BONES
    for k in ("q_ref", "q_bone", "q_rest"):
        assert_close(getattr(back, k), getattr(cal, k), 1e-15, k)
    sub = back.select(["lwri", "left_forearm"])
    assert_close(sub.q_bone, cal.q_bone[[2, 0]], 1e-15, "selected")
    with pytest.raises(ValueError, match=r"no offsets for sensors \['right_calf'\]"):
        back.select(["right_calf"])
    no_rest = ImuCalibration(BONES[:1], cal.q_ref[:1], cal.q_bone[:1])
    assert (
        read_imu_calibration(write_imu_calibration(tmp_path / f"b{suffix}", no_rest)).q_rest is None
    )


@pytest.mark.parametrize(
    "text, where, what",
    [
        ("[a]\nq_ref = [0, 0, 0, 1]\n", ":1:1:", "has no 'q_bone'"),
        ("[a]\nq_ref = [0, 0, 0, 1]\nq_bone = [0, 0, 1]\n", ":3:1:", "4 numbers"),
        ("[a]\nq_ref = [0, 0, 0, 3]\nq_bone = [0, 0, 0, 1]\n", ":2:1:", "norm 3"),
        (
            "[a]\nq_ref = [0, 0, 0, 1]\nq_bone = [0, 0, 0, 1]\nq_rest = [0, 0, 0, 1]\n"
            "[b]\nq_ref = [0, 0, 0, 1]\nq_bone = [0, 0, 0, 1]\n",
            ":1:1:",
            "q_rest for every sensor",
        ),
    ],
)
def test_malformed_calibration_names_the_line(tmp_path: Path, text, where, what) -> None:
    path = tmp_path / "cal.toml"
    path.write_text(text)
    with pytest.raises(FormatError, match=what) as e:
        read_imu_calibration(path)
    assert str(e.value).startswith(f"{path}{where}"), str(e.value)


def test_resampling_slerps_and_leaves_gaps_nan() -> None:
    t = torch.tensor([0.0, 0.1, 0.2, 0.3, 0.7, 0.8], dtype=torch.float64)  # a 0.4 s gap
    q = random_quats((6, 2), seed=5)
    q[2, 1] = torch.nan  # a missing reading of sensor 1
    new = torch.tensor([-0.05, 0.0, 0.05, 0.15, 0.25, 0.5, 0.75, 0.8, 0.9], dtype=torch.float64)
    out = resample_orientations(t, q, new)
    assert out.shape == (9, 2, 4)
    finite = torch.isfinite(out).all(-1)
    assert finite.tolist() == [
        [False, False],
        [True, True],
        [True, True],
        [True, False],
        [True, False],
        [False, False],
        [True, True],
        [True, True],
        [False, False],
    ]
    assert float(quat_equal_up_to_sign(out[1], q[0]).max()) < 1e-12  # exact sample times
    assert float(quat_equal_up_to_sign(out[7], q[5]).max()) < 1e-12
    mid = quat_slerp(q[0], q[1], torch.tensor(0.5, dtype=torch.float64))
    assert float(quat_geodesic(out[2], mid).max()) < 1e-9
    # halfway in time is halfway in angle
    a, b = quat_geodesic(q[4, 0], out[6, 0]), quat_geodesic(out[6, 0], q[5, 0])
    assert math.isclose(float(a), float(b), rel_tol=1e-9)
    wide = resample_orientations(t, q, new, max_gap=0.5)
    assert torch.isfinite(wide[5, 0]).all()
