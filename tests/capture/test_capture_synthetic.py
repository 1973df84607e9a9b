"""Fully synthetic end to end: a rig file, OpenPose-like JSON folders projected from a known motion,
an IMU CSV and calibration made from the ground truth -> ``fuse_capture`` -> exports -> back."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
import typer
from typer.testing import CliRunner

from fusepose.capture.cli import fuse
from fusepose.capture.export import read_pose_csv
from fusepose.capture.imu_files import (
    ImuCalibration,
    default_rest_frames,
    write_imu_calibration,
    write_imu_csv,
)
from fusepose.capture.pipeline import fuse_capture
from fusepose.data.synthetic.rig import RingRigConfig, ring_rig
from fusepose.imu import IMU_SETS, resolve_imu_joints
from fusepose.io_formats import read_trc
from fusepose.kinematics import forward_kinematics
from fusepose.rigs import write_toml_rig
from fusepose.rotations import quat_apply, quat_conj, quat_mul, rotvec_to_quat
from fusepose.skeleton import Skeleton
from helpers import random_quats

SKEL = Skeleton.preset("totalcapture16")
FPS, IMU_RATE, FRAMES = 25.0, 100.0, 40
BLIND = 7  # the frame only one camera sees: nothing can be triangulated


def motion(t: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Smooth local rotations ``(N, J, 4)`` and root positions ``(N, 3)`` at times ``t (N,)``."""
    J = SKEL.num_joints
    g = torch.Generator().manual_seed(3)
    amp = torch.rand(J, 3, generator=g, dtype=torch.float64) * 0.8
    freq = 0.3 + torch.rand(J, 3, generator=g, dtype=torch.float64)
    phase = torch.rand(J, 3, generator=g, dtype=torch.float64) * 6.0
    rv = amp * torch.sin(2 * math.pi * freq * t[:, None, None] + phase)
    rv[:, SKEL.root] = torch.stack([torch.zeros_like(t), torch.zeros_like(t), 0.5 * t], -1)
    root = torch.stack([200 * torch.sin(t), 100 * torch.cos(t), torch.full_like(t, 950.0)], -1)
    return rotvec_to_quat(rv), root


@pytest.fixture(scope="module")
def capture(tmp_path_factory) -> dict:
    root = tmp_path_factory.mktemp("capture")
    rest = SKEL.rest_pose(SKEL.default_bone_lengths(torch.float64))
    cams = ring_rig(RingRigConfig(num_cameras=4, dist_k1=-0.05), seed=1)
    write_toml_rig(cams, root / "rig.toml")
    t = torch.arange(FRAMES, dtype=torch.float64) / FPS
    L, root_pos = motion(t)
    truth = forward_kinematics(L, rest, SKEL, root_position=root_pos)
    seen = truth.clone()
    bad = torch.arange(FRAMES) % 3 == 0  # the detector swings both forearms 0.5 rad, in every view
    for j in (SKEL.index("lwri"), SKEL.index("rwri")):
        elbow = truth[bad, SKEL.parents[j]]
        forearm = truth[bad, j] - elbow
        axis = torch.linalg.cross(forearm, torch.tensor([0.3, 0.4, 1.0], dtype=torch.float64).expand_as(forearm))
        turn = rotvec_to_quat(0.5 * axis / axis.norm(dim=-1, keepdim=True))
        seen[bad, j] = elbow + quat_apply(turn, forearm)
    g = torch.Generator().manual_seed(0)
    for v, cam in enumerate(cams):
        uv = cam.project(seen) + torch.randn(FRAMES, SKEL.num_joints, 2, generator=g,
                                              dtype=torch.float64) * 1.0
        folder = root / "pose" / f"cam{v + 1}_json"
        folder.mkdir(parents=True)
        for f in range(FRAMES):
            kp = torch.cat([uv[f], torch.full((SKEL.num_joints, 1), 0.9, dtype=torch.float64)], -1)
            people = [] if f == BLIND and v > 0 else [{"pose_keypoints_2d": kp.flatten().tolist()}]
            (folder / f"cam{v + 1:02d}.{f:04d}.json").write_text(json.dumps({"people": people}))
    # IMUs: Eq. 5 inverted from the ground truth, at their own rate, one sensor with a gap
    bones = IMU_SETS["limbs8"]
    joints = resolve_imu_joints(SKEL, bones)
    ti = torch.arange(-0.2, FRAMES / FPS + 0.2, 1 / IMU_RATE, dtype=torch.float64)
    L_imu, root_imu = motion(ti)
    _, G = forward_kinematics(L_imu, rest, SKEL, root_position=root_imu, return_global=True)
    q_rest = default_rest_frames(SKEL, rest, joints)
    q_ref, q_bone = random_quats((8,), seed=10), random_quats((8,), seed=11)
    q_bw = quat_mul(G[:, list(joints)], q_rest)
    q_sensor = quat_mul(quat_mul(quat_conj(q_ref), q_bw), q_bone)
    gap = (ti > 0.5) & (ti < 0.7)
    q_sensor[gap, bones.index("left_forearm")] = torch.nan
    write_imu_csv(root / "imu.csv", ti, bones, q_sensor)
    write_imu_calibration(root / "imu_calibration.toml", ImuCalibration(bones, q_ref, q_bone))
    return {"root": root, "truth": truth, "bad": bad, "gap_frames": (t > 0.5) & (t < 0.7)}


def run(capture: dict, method: str):
    root = capture["root"]
    with pytest.warns(UserWarning, match="no detection"):  # the detector's keypoints: the joints
        return fuse_capture(root / "rig.toml", sorted((root / "pose").iterdir()), root / "imu.csv",
                            root / "imu_calibration.toml", method=method, layout=SKEL.names,
                            fps=FPS)


def mpjpe(a: torch.Tensor, b: torch.Tensor) -> float:
    return float((a - b).norm(dim=-1).nanmean())


@pytest.mark.parametrize("method", ["kinefuse", "naivefuse"])
def test_fusion_lowers_the_error_of_the_triangulated_pose(capture, method) -> None:
    r = run(capture, method)
    truth, bad = capture["truth"], capture["bad"]
    assert r.valid.tolist() == [f != BLIND for f in range(FRAMES)]
    assert torch.isnan(r.triangulated[BLIND]).all() and torch.isnan(r.fused[BLIND]).all()
    ok = r.valid
    tri, fused = mpjpe(r.triangulated[ok], truth[ok]), mpjpe(r.fused[ok], truth[ok])
    wrists = [SKEL.index("lwri"), SKEL.index("rwri")]
    tri_w = mpjpe(r.triangulated[ok & bad][:, wrists], truth[ok & bad][:, wrists])
    fused_w = mpjpe(r.fused[ok & bad][:, wrists], truth[ok & bad][:, wrists])
    print(f"\n{method}: MPJPE triangulated {tri:.1f} mm -> fused {fused:.1f} mm; corrupted wrists "
          f"{tri_w:.1f} -> {fused_w:.1f} mm")
    assert fused < 0.8 * tri and fused_w < 0.3 * tri_w
    forearm = r.imu_bones.index("left_forearm")
    assert torch.isnan(r.imu_rotations[capture["gap_frames"], forearm]).all()
    assert not r.replaced[capture["gap_frames"], forearm].any()  # no reading, vision kept
    assert r.replaced[ok & bad][:, [r.imu_bones.index("left_forearm"),
                                    r.imu_bones.index("right_forearm")]].float().mean() > 0.8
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
    assert torch.isnan(r.fused[BLIND]).all() and torch.isfinite(r.fused[ok]).all()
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
    assert npz["valid"].tolist() == r.valid.tolist() and list(npz["joint_names"]) == list(SKEL.names)
    js = json.loads(written["json"].read_text())
    assert js["fused"][BLIND][0] == [None, None, None] and js["method"] == "kinefuse"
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
    with pytest.warns(UserWarning), pytest.raises(ValueError, match="3 keypoint folders for 4"):
        fuse_capture(root / "rig.toml", dirs[:3], method="none", **kw)


@pytest.mark.filterwarnings("ignore:no detection")
def test_cli_fuse_writes_the_exports(capture, tmp_path: Path) -> None:
    root = capture["root"]
    app = typer.Typer()
    app.command("fuse")(fuse)  # the registration line of fusepose.cli
    app.command("noop")(lambda: None)  # two commands: the subcommand name is then required
    args = ["fuse", str(root / "rig.toml"), *map(str, sorted((root / "pose").iterdir())),
            "--out", str(tmp_path), "--layout", ",".join(SKEL.names), "--fps", "25"]
    res = CliRunner().invoke(app, [*args, "--imu", str(root / "imu.csv"),
                                   "--calibration", str(root / "imu_calibration.toml")])
    assert res.exit_code == 0, res.output
    assert "bone_length_std_fused_mm" in res.output
    for name in ("capture_fused.csv", "capture_triangulated.csv", "capture.npz", "capture.json",
                 "capture_fused.trc"):
        assert (tmp_path / name).is_file(), name
    res = CliRunner().invoke(app, args)  # kinefuse without IMU files
    assert res.exit_code != 0 and "--imu" in res.output
    res = CliRunner().invoke(app, [*args[:-4], "--method", "none"])  # BODY_25B is not 16 keypoints
    assert res.exit_code == 1 and "16 keypoints per person, layout has 25" in res.output
