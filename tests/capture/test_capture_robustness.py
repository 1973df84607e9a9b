"""``fusepose fuse`` on bad inputs and used folders: one-line errors (exit 2) naming the file,
output folders refused or replaced as one set, person selection and IMU clocks that cannot
silently go wrong."""

from __future__ import annotations

import json
import math
import os
import stat
from pathlib import Path

import pytest
import torch
import typer
from synthetic_capture import fuse_args
from typer.testing import CliRunner

from fusepose.capture.cli import fuse
from fusepose.capture.imu_files import (
    ImuCalibration,
    read_imu_calibration,
    read_imu_csv,
    write_imu_calibration,
    write_imu_csv,
)
from fusepose.capture.keypoints import read_openpose_folders
from fusepose.data.synthetic.rig import RingRigConfig, ring_rig
from fusepose.imu import IMU_SETS
from fusepose.io.errors import FormatError
from fusepose.io.folders import MARKER
from fusepose.io.rigs import write_toml_rig
from fusepose.skeleton import Skeleton
from helpers import random_quats

SKEL = Skeleton.preset("totalcapture16")
FPS, FRAMES = 25.0, 8
app = typer.Typer()
app.command()(fuse)


@pytest.fixture(scope="module")
def capture(tmp_path_factory) -> Path:
    """3 cameras, ``FRAMES`` frames of a standing subject swaying, IMUs at 100 Hz (seconds)."""
    root = tmp_path_factory.mktemp("capture")
    cams = ring_rig(RingRigConfig(num_cameras=3), seed=1)
    write_toml_rig(cams, root / "rig.toml")
    rest = SKEL.rest_pose(SKEL.default_bone_lengths(torch.float64))
    for v, cam in enumerate(cams):
        folder = root / "pose" / f"cam{v + 1}_json"
        folder.mkdir(parents=True)
        for f in range(FRAMES):
            pose = rest + torch.tensor([10.0 * f, 0.0, 950.0], dtype=torch.float64)
            uv = cam.project(pose)
            kp = torch.cat([uv, torch.full((SKEL.num_joints, 1), 0.9, dtype=torch.float64)], -1)
            (folder / f"cam{v + 1:02d}.{f:04d}.json").write_text(
                json.dumps({"people": [{"pose_keypoints_2d": kp.flatten().tolist()}]})
            )
    bones = IMU_SETS["limbs8"]
    ti = torch.arange(0.0, FRAMES / FPS + 0.2, 0.01, dtype=torch.float64)
    write_imu_csv(root / "imu.csv", ti, bones, random_quats((len(ti), 8), seed=2))
    write_imu_calibration(
        root / "calib.toml",
        ImuCalibration(bones, random_quats((8,), seed=3), random_quats((8,), seed=4)),
    )
    return root


def _args(root: Path, out: Path, *extra: str) -> list[str]:
    return fuse_args(root, out, *extra)


def _imu(root: Path) -> list[str]:
    return ["--imu", str(root / "imu.csv"), "--calibration", str(root / "calib.toml")]


def _invoke(args: list[str]):
    return CliRunner().invoke(app, args)


def _one_line_error(r, *names: str) -> str:
    assert r.exit_code == 2, r.output
    assert r.exception is None or isinstance(r.exception, SystemExit), r.exception
    lines = [x for x in r.output.splitlines() if x.strip()]
    errors = [x for x in lines if x.startswith("error: ")]
    assert len(errors) == 1 and "Traceback" not in r.output, r.output
    for name in names:
        assert name in errors[0], errors[0]
    return errors[0]


# ------------------------------------------------------------------ item 2, 3: output folders
def test_a_folder_of_the_users_is_refused_and_left_alone(capture, tmp_path) -> None:
    out = tmp_path / "mine"
    out.mkdir()
    (out / "README.md").write_text("my notes")
    r = _invoke(_args(capture, out, "--method", "none"))
    _one_line_error(r, str(out), "--overwrite")
    assert sorted(p.name for p in out.iterdir()) == ["README.md"]
    r = _invoke(_args(capture, out, "--method", "none", "--overwrite"))
    assert r.exit_code == 0, r.output
    assert (out / "README.md").read_text() == "my notes"  # not one of the exports: kept
    assert (out / "capture.json").is_file() and (out / MARKER).is_file()


def test_a_rerun_replaces_the_set_with_the_umask_modes_and_no_tmp(capture, tmp_path) -> None:
    out = tmp_path / "out"
    old = os.umask(0o022)
    try:
        assert _invoke(_args(capture, out, "--method", "none")).exit_code == 0
        first = {p.name: p.read_bytes() for p in out.iterdir()}
        (out / "capture_fused.csv").chmod(0o600)  # replaced files get the umask's mode again
        r = _invoke(_args(capture, out, "--method", "none", "--fps", "50"))
        assert r.exit_code == 0, r.output
    finally:
        os.umask(old)
    assert sorted(p.name for p in out.iterdir()) == sorted(first)
    assert first[".fusepose-output"] == (out / MARKER).read_bytes()
    assert json.loads((out / "capture.json").read_text())["diagnostics"]["fps"] == 50.0
    for p in out.iterdir():
        assert stat.S_IMODE(p.stat().st_mode) == 0o644, p
    assert stat.S_IMODE(out.stat().st_mode) == 0o755
    assert [p.name for p in tmp_path.iterdir()] == ["out"]  # no staging folder, no .tmp


def test_a_failing_export_leaves_the_previous_set_whole(capture, tmp_path, monkeypatch) -> None:
    out = tmp_path / "out"
    assert _invoke(_args(capture, out, "--method", "none")).exit_code == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    from fusepose.capture import export

    def broken(*args, **kwargs):
        raise OSError(28, "No space left on device", "capture_fused.trc")

    monkeypatch.setattr(export, "write_trc", broken)  # the last of the set fails
    r = _invoke(_args(capture, out, "--method", "none", "--fps", "50"))
    _one_line_error(r, "capture_fused.trc", "No space left")
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert [p.name for p in tmp_path.iterdir()] == ["out"]


def test_a_killed_transaction_leaves_nothing_behind_after_the_next_run(capture, tmp_path) -> None:
    out = tmp_path / "out"
    stale = tmp_path / ".out.fusepose-999999999-abc"  # pid that cannot be alive
    stale.mkdir()
    (stale / ".capture.json.x.tmp").write_text("half")
    assert _invoke(_args(capture, out, "--method", "none")).exit_code == 0
    assert [p.name for p in tmp_path.iterdir()] == ["out"]


@pytest.mark.parametrize("fps", ["0", "-25", "nan"])
def test_a_bad_fps_is_refused_before_anything_is_written(capture, tmp_path, fps) -> None:
    out = tmp_path / "out"
    r = _invoke([*_args(capture, out, "--method", "none"), "--fps", fps])
    _one_line_error(r, "fps")
    assert not out.exists()


# ------------------------------------------------------------------ item 12: one-line errors
def test_out_pointing_at_a_file(capture, tmp_path) -> None:
    target = tmp_path / "file.txt"
    target.write_text("x")
    _one_line_error(_invoke(_args(capture, target, "--method", "none")), str(target))
    assert target.read_text() == "x"


def test_a_missing_rig_file(capture, tmp_path) -> None:
    for name in ("nope.toml", "nope.cal"):
        args = _args(capture, tmp_path / "o", "--method", "none")
        args[0] = str(tmp_path / name)
        _one_line_error(_invoke(args), name)


def test_a_null_keypoint_and_a_directory_named_json(capture, tmp_path) -> None:
    import shutil

    root = tmp_path / "c"
    shutil.copytree(capture, root)
    f = root / "pose" / "cam2_json" / "cam02.0003.json"
    data = json.loads(f.read_text())
    data["people"][0]["pose_keypoints_2d"][4] = None
    f.write_text(json.dumps(data))
    # one bad file of the camera's 8: a missing frame there, named in a warning and capture.json
    r = _invoke(_args(root, tmp_path / "o", "--method", "none"))
    assert r.exit_code == 0, r.output
    assert "warning: 1 detection file(s) could not be read" in r.output and str(f) in r.output
    report = json.loads((tmp_path / "o" / "capture.json").read_text())["diagnostics"]
    assert report["unreadable_files"][0].startswith(f"{f}:1: person 0")
    assert report["frames_without_detection"]["cam2_json"] == [3]
    shutil.copy(capture / "pose" / "cam2_json" / "cam02.0003.json", f)
    (root / "pose" / "cam1_json" / "cam01.0009.json").mkdir()  # a frame no other camera has
    r = _invoke(_args(root, tmp_path / "o2", "--method", "none"))
    assert r.exit_code == 0 and "cam01.0009.json: is a directory" in r.output, r.output
    for g in sorted((root / "pose" / "cam2_json").glob("*.json"))[:5]:  # 5 of 8: not OpenPose
        g.write_text("[1, 2]")
    _one_line_error(_invoke(_args(root, tmp_path / "o3", "--method", "none")), "no 'people' list")


def test_a_binary_calibration_a_bom_and_a_header_only_csv(capture, tmp_path) -> None:
    binary = tmp_path / "calib.toml"
    binary.write_bytes(b"\x89PNG\r\n\x1a\n\xff\xfe\x00")
    args = _args(capture, tmp_path / "o") + [
        "--imu",
        str(capture / "imu.csv"),
        "--calibration",
        str(binary),
    ]
    _one_line_error(_invoke(args), str(binary))
    header_only = tmp_path / "imu.csv"
    header_only.write_text((capture / "imu.csv").read_text().splitlines()[0] + "\n")
    args = _args(capture, tmp_path / "o") + [
        "--imu",
        str(header_only),
        "--calibration",
        str(capture / "calib.toml"),
    ]
    _one_line_error(_invoke(args), str(header_only), "no readings")
    bom = tmp_path / "bom.csv"
    bom.write_bytes(b"\xef\xbb\xbf" + (capture / "imu.csv").read_bytes())
    assert read_imu_csv(bom).bones == read_imu_csv(capture / "imu.csv").bones


def test_a_calibration_directory_named_json(capture, tmp_path) -> None:
    d = tmp_path / "calib.json"
    d.mkdir()
    args = _args(capture, tmp_path / "o") + [
        "--imu",
        str(capture / "imu.csv"),
        "--calibration",
        str(d),
    ]
    _one_line_error(_invoke(args), str(d))


# ------------------------------------------------------------------ item 10: JSON booleans
def test_json_booleans_are_not_a_quaternion(tmp_path) -> None:
    p = tmp_path / "c.json"
    p.write_text(
        json.dumps({"lwri": {"q_ref": [False, False, False, True], "q_bone": [0.0, 0.0, 0.0, 1.0]}})
    )
    with pytest.raises(FormatError, match=r"c\.json.*lwri\.q_ref must be 4 numbers"):
        read_imu_calibration(p)


# ------------------------------------------------------------------ item 4: person selection
def _people(folder: Path, frame: int, people: list[list[float]]) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    data = {"people": [{"pose_keypoints_2d": p} for p in people]}
    (folder / f"cam.{frame:04d}.json").write_text(json.dumps(data))  # NaN, Infinity as JSON5


def _person(x: float, conf: float, J: int = 17) -> list[float]:
    return [v for j in range(J) for v in (x + j, 100.0 + j, conf)]


@pytest.mark.parametrize(
    "where, value", [(2, math.nan), (2, math.inf), (0, math.nan), (1, -math.inf)]
)
def test_a_non_finite_keypoint_is_missing_not_a_reason_to_switch(tmp_path, where, value) -> None:
    a = tmp_path / "cam1"
    for f in range(3):
        main, background = _person(100.0 + f, 0.9), _person(900.0, 0.6)
        if f == 1:
            main[3 * 5 + where] = value  # keypoint 5 of the main subject
        _people(a, f, [background, main])
    det = read_openpose_folders([a], layout="coco17")
    assert det.points[:, 0, 0, 0].tolist() == [100.0, 101.0, 102.0]
    assert torch.isnan(det.points[1, 0, 5]).all() and det.confidences[1, 0, 5] == 0


def test_an_infinite_background_confidence_does_not_win(tmp_path) -> None:
    a = tmp_path / "cam1"
    for f in range(2):
        background = _person(900.0, 0.3)
        background[2] = math.inf
        _people(a, f, [background, _person(100.0, 0.9)])
    det = read_openpose_folders([a], layout="coco17")
    assert det.points[:, 0, 0, 0].tolist() == [100.0, 100.0]


def test_a_switch_of_person_is_warned(tmp_path) -> None:
    a = tmp_path / "cam1"
    _people(a, 0, [_person(100.0, 0.9), _person(800.0, 0.3)])
    _people(a, 1, [_person(104.0, 0.3), _person(800.0, 0.9)])
    with pytest.warns(UserWarning, match=r"cam1.*frames \[1\].*select='track'"):
        read_openpose_folders([a], layout="coco17")


# ------------------------------------------------------------------ item 5: IMU clock units
def test_imu_timestamps_in_ms_are_refused_and_the_unit_option_reads_them(capture, tmp_path) -> None:
    s = read_imu_csv(capture / "imu.csv")
    ms = tmp_path / "imu_ms.csv"
    write_imu_csv(ms, s.times * 1000.0, s.bones, s.quaternions)
    args = _args(capture, tmp_path / "o") + [
        "--imu",
        str(ms),
        "--calibration",
        str(capture / "calib.toml"),
    ]
    line = _one_line_error(_invoke(args), str(ms), "--imu-time-unit")
    assert "0.1 Hz" in line
    r = _invoke(args + ["--imu-time-unit", "ms"])
    assert r.exit_code == 0, r.output
    assert (
        json.loads((tmp_path / "o" / "capture.json").read_text())["diagnostics"]["imu_coverage"]
        == 1.0
    )
    us = tmp_path / "imu_us.csv"
    write_imu_csv(us, s.times * 1e6, s.bones, s.quaternions)
    assert torch.allclose(read_imu_csv(us, time_unit="us").times, s.times)


def test_imu_readings_that_barely_overlap_the_camera_span_are_refused(capture, tmp_path) -> None:
    s = read_imu_csv(capture / "imu.csv")
    slow = tmp_path / "imu_slow.csv"  # 2 Hz: one reading inside a 0.28 s capture of 8 frames
    write_imu_csv(slow, torch.tensor([0.0, 0.5]), s.bones, s.quaternions[:2])
    args = _args(capture, tmp_path / "o") + [
        "--imu",
        str(slow),
        "--calibration",
        str(capture / "calib.toml"),
    ]
    _one_line_error(_invoke(args), str(slow), "camera")


def test_a_binary_rig_and_a_method_without_imus(capture, tmp_path) -> None:
    rig = tmp_path / "rig.toml"
    rig.write_bytes(b"\x00\x01\xfe\xff binary")
    args = _args(capture, tmp_path / "o", "--method", "none")
    args[0] = str(rig)
    _one_line_error(_invoke(args), str(rig), "UTF-8")
    _one_line_error(_invoke(_args(capture, tmp_path / "o")), "--imu", "--calibration")
