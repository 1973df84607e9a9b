"""Fully synthetic end to end: a rig file, OpenPose-like JSON folders projected from a known motion,
an IMU CSV and calibration made from the ground truth -> ``fuse_capture`` -> exports -> back."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
import typer
from synthetic_capture import BLIND, FPS, FRAMES, SKEL, fuse_args, make_capture
from typer.testing import CliRunner

from fusepose.capture.cli import fuse
from fusepose.capture.export import read_pose_csv
from fusepose.capture.pipeline import fuse_capture
from fusepose.io.trc import read_trc


@pytest.fixture(scope="module")
def capture(tmp_path_factory) -> dict:
    return make_capture(tmp_path_factory.mktemp("capture"))


def run(capture: dict, method: str):
    root = capture["root"]
    with pytest.warns(UserWarning, match="no detection"):  # the detector's keypoints: the joints
        return fuse_capture(
            root / "rig.toml",
            sorted((root / "pose").iterdir()),
            root / "imu.csv",
            root / "imu_calibration.toml",
            method=method,
            layout=SKEL.names,
            fps=FPS,
        )


def mpjpe(a: torch.Tensor, b: torch.Tensor) -> float:
    return float((a - b).norm(dim=-1).nanmean())


@pytest.mark.parametrize("method", ["kinefuse", "naivefuse"])
def test_fusion_lowers_the_error_of_the_triangulated_pose(capture, method) -> None:
    r = run(capture, method)
    truth, bad = capture["truth"], capture["bad"]
    assert r.valid.tolist() == [f != BLIND for f in range(FRAMES)]
    ok = r.valid
    assert torch.isnan(r.triangulated[BLIND]).all()
    # the blind frame is a one-frame gap: filled in kinematic space, marked, near the truth
    assert r.filled[BLIND].all() and int(r.filled.sum()) == SKEL.num_joints
    assert mpjpe(r.fused[BLIND], truth[BLIND]) < 3 * mpjpe(r.fused[ok], truth[ok])
    tri, fused = mpjpe(r.triangulated[ok], truth[ok]), mpjpe(r.fused[ok], truth[ok])
    wrists = [SKEL.index("lwri"), SKEL.index("rwri")]
    tri_w = mpjpe(r.triangulated[ok & bad][:, wrists], truth[ok & bad][:, wrists])
    fused_w = mpjpe(r.fused[ok & bad][:, wrists], truth[ok & bad][:, wrists])
    print(
        f"\n{method}: MPJPE triangulated {tri:.1f} mm -> fused {fused:.1f} mm; corrupted wrists "
        f"{tri_w:.1f} -> {fused_w:.1f} mm"
    )
    assert fused < 0.8 * tri and fused_w < 0.3 * tri_w
    forearm = r.imu_bones.index("left_forearm")
    assert torch.isnan(r.imu_rotations[capture["gap_frames"], forearm]).all()
    assert not r.replaced[capture["gap_frames"], forearm].any()  # no reading, vision kept
    assert (
        r.replaced[ok & bad][
            :, [r.imu_bones.index("left_forearm"), r.imu_bones.index("right_forearm")]
        ]
        .float()
        .mean()
        > 0.8
    )
    if method == "kinefuse":  # FK on the rest pose: every bone keeps its length
        lengths = SKEL.bone_lengths(r.fused[ok])
        assert float((lengths - r.bone_lengths).abs().max()) < 1e-6


def test_adadeepfuse_with_the_shipped_weights(capture) -> None:
    # This capture's IMUs are exact and its motion random rotations of every joint, unlike the
    # studio the weights learnt from: AdaDeepFuse mends the swung forearms as KineFuse does,
    # less well than KineFuse (docs/adadeepfuse.md: what the weights learnt does not carry over
    # to exact IMUs), and keeps every bone's length.
    r = run(capture, "adadeepfuse")
    truth, bad, ok = capture["truth"], capture["bad"], r.valid
    wrists = [SKEL.index("lwri"), SKEL.index("rwri")]
    tri_w = mpjpe(r.triangulated[ok & bad][:, wrists], truth[ok & bad][:, wrists])
    fused_w = mpjpe(r.fused[ok & bad][:, wrists], truth[ok & bad][:, wrists])
    assert fused_w < 0.3 * tri_w
    # the blind frame is filled over its one-frame gap, as with KineFuse
    assert r.filled[BLIND].all() and torch.isfinite(r.fused[ok]).all()
    lengths = SKEL.bone_lengths(r.fused[ok])
    assert float((lengths - r.bone_lengths).abs().max()) < 1e-3  # float32 FK


def test_exports_parse_back(capture, tmp_path: Path) -> None:
    r = run(capture, "kinefuse")
    written = r.save(tmp_path, fps=FPS)
    poses, names, frames = read_pose_csv(written["csv"])
    assert names == SKEL.names and frames.tolist() == list(range(FRAMES))
    assert torch.equal(torch.isnan(poses), torch.isnan(r.fused))
    assert float((poses - r.fused).nan_to_num().abs().max()) < 1e-9
    npz = np.load(written["npz"])
    assert np.allclose(npz["fused"], r.fused.numpy(), equal_nan=True)
    assert npz["valid"].tolist() == r.valid.tolist() and list(npz["joint_names"]) == list(
        SKEL.names
    )
    js = json.loads(written["json"].read_text())
    assert js["triangulated"][BLIND][0] == [None, None, None] and js["method"] == "kinefuse"
    assert js["filled"][BLIND] == [True] * SKEL.num_joints
    assert js["diagnostics"]["valid_fraction"] == pytest.approx((FRAMES - 1) / FRAMES)
    trc = read_trc(written["trc"])
    assert trc.units == "m" and trc.rate == FPS and trc.names == list(SKEL.names)
    back = trc.positions[..., [2, 0, 1]] * 1000.0  # Pose2Sim's Y-up axes back to the world's
    assert float((back - r.fused).nan_to_num().abs().max()) < 1e-6
    assert not list(tmp_path.glob(".*.tmp"))


def test_method_none_and_argument_errors(capture) -> None:
    root = capture["root"]
    dirs = sorted((root / "pose").iterdir())
    kw = {"layout": SKEL.names, "fps": FPS}
    with pytest.warns(UserWarning):
        r = fuse_capture(root / "rig.toml", root / "pose", method="none", **kw)  # parent folder
    assert r.replaced is None and torch.equal(r.fused.nan_to_num(), r.triangulated.nan_to_num())
    with pytest.raises(ValueError, match="needs imu_csv and calibration"):
        fuse_capture(root / "rig.toml", dirs, method="kinefuse", **kw)
    with pytest.raises(ValueError, match="method must be one of"):
        fuse_capture(root / "rig.toml", dirs, method="adafuse", **kw)
    # three of the four cameras' folders, named: fused with those (tests/capture/test_checks.py)
    with pytest.warns(UserWarning, match="3 of the rig's 4 cameras, matched by name"):
        fuse_capture(root / "rig.toml", dirs[:3], method="none", **kw)
    with pytest.warns(UserWarning), pytest.raises(ValueError, match="5 keypoint folders for 4"):
        fuse_capture(root / "rig.toml", [*dirs, dirs[0]], method="none", **kw)


@pytest.mark.filterwarnings("ignore:no detection")
def test_cli_fuse_writes_the_exports(capture, tmp_path: Path) -> None:
    root = capture["root"]
    app = typer.Typer()
    app.command("fuse")(fuse)  # the registration line of fusepose.cli
    app.command("noop")(lambda: None)  # two commands: the subcommand name is then required
    args = ["fuse", *fuse_args(root, tmp_path)]
    res = CliRunner().invoke(
        app,
        [
            *args,
            "--imu",
            str(root / "imu.csv"),
            "--calibration",
            str(root / "imu_calibration.toml"),
        ],
    )
    assert res.exit_code == 0, res.output
    assert "bone_length_std_fused_mm" in res.output
    for name in (
        "capture_fused.csv",
        "capture_triangulated.csv",
        "capture.npz",
        "capture.json",
        "capture_fused.trc",
        "capture_fused.c3d",
    ):
        assert (tmp_path / name).is_file(), name
    ezc3d = pytest.importorskip("ezc3d")  # the C3D holds the fused joints, mm, world axes
    c3d = ezc3d.c3d(str(tmp_path / "capture_fused.c3d"))
    fused = np.load(tmp_path / "capture.npz")["fused"]
    got = c3d["data"]["points"][:3].transpose(2, 1, 0)
    assert list(c3d["parameters"]["POINT"]["LABELS"]["value"]) == list(SKEL.names)
    assert got.shape == fused.shape and bool((np.isnan(got) == np.isnan(fused)).all())
    assert float(np.nanmax(np.abs(got - fused))) < 1e-3
    only = tmp_path / "only"  # --exports: those files (and the resolved fuse.toml) alone
    args_only = [a if a != str(tmp_path) else str(only) for a in args]
    res = CliRunner().invoke(app, [*args_only, "--method", "none", "--exports", "npz,trc"])
    assert res.exit_code == 0, res.output
    names = sorted(p.name for p in only.iterdir() if not p.name.startswith("."))
    assert names == ["capture.npz", "capture_fused.trc", "fuse.toml"]
    assert 'exports = ["npz", "trc"]' in (only / "fuse.toml").read_text()
    res = CliRunner().invoke(app, args)  # kinefuse without IMU files
    assert res.exit_code != 0 and "--imu" in res.output
    views = map(str, sorted((root / "pose").iterdir()))
    default_layout = ["fuse", str(root / "rig.toml"), *views, "--fps", "25", "--out", str(tmp_path)]
    res = CliRunner().invoke(app, [*default_layout, "--method", "none"])  # auto: no preset of 16
    assert res.exit_code == 2 and "16 keypoints per person match no known layout" in res.output
    res = CliRunner().invoke(app, [*default_layout, "--method", "none", "--layout", "body25b"])
    assert res.exit_code == 2 and "16 keypoints per person, layout has 25" in res.output
