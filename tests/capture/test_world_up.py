"""The world's up axis (:mod:`fusepose.capture.world_up`): parsing, the rotation, the subject's up
found from its legs, and ``fuse_capture(world_up=...)`` on a rig whose world is y down (as
aniposelib's first-camera world): warned about by default, and with ``world_up="-y"`` the same
result as the z-up rig, with the sensor offsets found from the capture or read from a file."""

from __future__ import annotations

import math

import pytest
import roma
import torch
from test_capture_imu_auto import FPS, OFFSET, SKEL, capture  # noqa: F401 (the fixture)

from fusepose.capture.imu_files import ImuCalibration, read_imu_calibration
from fusepose.capture.pipeline import fuse_capture
from fusepose.capture.world_up import (
    angle_deg,
    parse_world_up,
    rotate_cameras,
    subject_up,
    world_rotation,
)
from fusepose.data.synthetic.procedural import generate_sequence, make_subjects
from fusepose.data.synthetic.rig import RingRigConfig, ring_rig
from fusepose.io.rigs import read_toml_rig, write_toml_rig
from fusepose.rotations import quat_mul, rotmat_to_quat
from fusepose.skeleton import Skeleton

Z = torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64)
#: The y-down world of the tests: x' = B x turns fusepose's z into -y.
B = roma.rotvec_to_rotmat(torch.tensor([math.pi / 2, 0.0, 0.0], dtype=torch.float64))


@pytest.mark.parametrize(
    ("text", "up"),
    [("z", (0, 0, 1)), ("-y", (0, -1, 0)), ("+X", (1, 0, 0)), ("0, 0, -2", (0, 0, -1))],
)
def test_world_up_is_parsed(text: str, up: tuple) -> None:
    assert torch.equal(parse_world_up(text), torch.tensor(up, dtype=torch.float64))
    assert parse_world_up(" Auto ") == "auto"


@pytest.mark.parametrize("bad", ["up", "--y", "1,2", "0,0,0", "nan,0,1", [1.0, 0.0]])
def test_a_bad_world_up_names_what_is_allowed(bad) -> None:
    with pytest.raises(ValueError, match=r"world_up must be 'auto', an axis .* got"):
        parse_world_up(bad)


@pytest.mark.parametrize("up", [(0, -1, 0), (0.3, -0.2, 0.9), (0, 0, -1), (0, 0, 1), (1, 1, 0)])
def test_world_rotation_takes_up_to_z_by_the_smallest_turn(up: tuple) -> None:
    u = torch.tensor(up, dtype=torch.float64)
    u = u / u.norm()
    A = world_rotation(u)
    torch.testing.assert_close(A @ u, Z, atol=1e-12, rtol=0)
    torch.testing.assert_close(A @ A.T, torch.eye(3, dtype=torch.float64), atol=1e-12, rtol=0)
    assert float(torch.linalg.det(A)) == pytest.approx(1.0)
    # the smallest turn: its angle is the angle between up and z
    angle = float(roma.rotmat_to_rotvec(A).norm())
    assert angle == pytest.approx(math.radians(angle_deg(u, Z)), abs=1e-9)


def test_rotated_cameras_see_the_turned_points_where_they_saw_the_points() -> None:
    cams = ring_rig(RingRigConfig(num_cameras=3, dist_k1=-0.05), seed=4)
    x = torch.randn(20, 3, dtype=torch.float64) * 400 + torch.tensor([0, 0, 900.0]).double()
    for cam, turned in zip(cams, rotate_cameras(cams, B), strict=True):
        torch.testing.assert_close(turned.project(x @ B.T), cam.project(x), atol=1e-9, rtol=0)


@pytest.mark.parametrize("kind", ["walking", "acting", "freestyle"])
def test_the_subjects_up_is_found_from_its_legs_in_any_world(kind: str) -> None:
    seq = generate_sequence(kind, make_subjects(1, seed=3)[0], 600, 60.0, 3, torch.float64)
    rest = SKEL.rest_pose(seq.bone_lengths)
    tilted = roma.rotvec_to_rotmat(torch.tensor([0.4, -1.2, 0.3], dtype=torch.float64))
    poses = seq.positions @ tilted.T
    poses[::7, SKEL.index("lank")] = math.nan  # a leg unseen now and then
    up, frames = subject_up(poses, rest, SKEL)
    print(f"\n{kind}: the subject's up {angle_deg(up, tilted @ Z):.2f} deg from the truth")
    assert angle_deg(up, tilted @ Z) < 6.0  # the subject leans, the legs swing
    assert frames > 500


def test_a_skeleton_without_legs_takes_its_pelvis_and_too_few_frames_give_none() -> None:
    names = ("pelvis", "rhip", "lhip", "spine", "neck")
    skel = Skeleton.from_parent_names(names, (None, "pelvis", "pelvis", "pelvis", "spine"))
    rest = torch.tensor(
        [[0, 0, 0], [-100, 0, 0], [100, 0, 0], [0, 0, 200], [0, 0, 400]], dtype=torch.float64
    )
    turn = roma.rotvec_to_rotmat(torch.tensor([1.0, 0.2, 0.0], dtype=torch.float64))
    poses = (rest @ turn.T).expand(10, -1, -1).clone()
    up, frames = subject_up(poses, rest, skel)
    torch.testing.assert_close(up, turn @ Z, atol=1e-9, rtol=0)
    assert frames == 10
    poses[2:, 1:3] = math.nan  # two frames alone show the root's children
    assert subject_up(poses, rest, skel) == (None, 0)


def _y_down_rig(capture: dict) -> None:  # noqa: F811 (the fixture's name)
    root = capture["root"]
    if not (root / "rig_y_down.toml").exists():
        write_toml_rig(
            rotate_cameras(read_toml_rig(root / "rig.toml"), B), root / "rig_y_down.toml"
        )
        cal = read_imu_calibration(root / "true.toml")
        q_b = rotmat_to_quat(B).expand_as(cal.q_ref)  # the sensors' references in that world
        ImuCalibration(cal.bones, quat_mul(q_b, cal.q_ref), cal.q_bone, cal.q_rest).write(
            root / "true_y_down.toml"
        )


def _run(capture: dict, rig: str, calibration: str, **kw):  # noqa: F811
    root = capture["root"]
    return fuse_capture(
        root / rig,
        sorted((root / "pose").iterdir()),
        root / "imu.csv",
        calibration if calibration == "auto" else root / calibration,
        layout=SKEL.names,
        fps=FPS,
        imu_time_offset=OFFSET,
        bone_lengths=capture["bone_lengths"],
        **kw,
    )


def test_a_y_down_rig_is_warned_about_and_fuses_as_z_up_once_told(capture) -> None:  # noqa: F811
    _y_down_rig(capture)
    truth = capture["truth"]
    err = lambda r: float((r.fused - truth).norm(dim=-1).nanmean())  # noqa: E731
    z_up = _run(capture, "rig.toml", "auto")
    with pytest.warns(UserWarning, match=r"stands along -y of the rig's world.*--world-up -y"):
        silent = _run(capture, "rig_y_down.toml", "auto")
    told = _run(capture, "rig_y_down.toml", "auto", world_up="-y")
    print(
        f"\nKineFuse MPJPE: z-up rig {err(z_up):.2f} mm, y-down rig as z up "
        f"{float((silent.fused @ B - truth).norm(dim=-1).nanmean()):.2f} mm, told -y "
        f"{err(told):.2f} mm"
    )
    assert any("stands along -y" in w for w in silent.diagnostics["warnings"])
    assert not any("stands along" in w for w in told.diagnostics.get("warnings", []))
    torch.testing.assert_close(told.fused, z_up.fused, atol=1e-6, rtol=0, equal_nan=True)
    d = told.diagnostics["world_up"]
    assert d["option"] == "-y" and d["rig_up"] == [0.0, -1.0, 0.0]
    torch.testing.assert_close(torch.tensor(d["rotation"]).double(), B.T, atol=1e-12, rtol=0)
    assert d["subject_tilt_deg"] < 5.0
    # offsets from a file are in the rig's world: turned with it
    from_file = _run(capture, "rig_y_down.toml", "true_y_down.toml", world_up="-y")
    true = _run(capture, "rig.toml", "true.toml")
    torch.testing.assert_close(from_file.fused, true.fused, atol=1e-6, rtol=0, equal_nan=True)
    # auto: the legs' up, a few degrees off, the result close to the z-up one's
    auto = _run(capture, "rig_y_down.toml", "auto", world_up="auto")
    A = torch.tensor(auto.diagnostics["world_up"]["rotation"], dtype=torch.float64)
    assert angle_deg(A.T @ Z, B @ Z) < 3.0
    back = auto.fused @ (A @ B)  # output = A B x: back in the truth's world
    auto_err = float((back - truth).norm(dim=-1).nanmean())
    print(f"world_up auto: {angle_deg(A.T @ Z, B @ Z):.2f} deg off, MPJPE {auto_err:.2f} mm")
    assert abs(auto_err - err(z_up)) < 1.0


def test_cli_world_up_reaches_the_pipeline_and_the_written_config(capture, tmp_path) -> None:  # noqa: F811
    import json

    import typer
    from typer.testing import CliRunner

    from fusepose.capture.cli import fuse

    _y_down_rig(capture)
    root = capture["root"]
    app = typer.Typer()
    app.command("fuse")(fuse)
    app.command("noop")(lambda: None)
    views = [str(p) for p in sorted((root / "pose").iterdir())]
    base = [str(root / "rig_y_down.toml"), *views, "--layout", ",".join(SKEL.names)]
    base += ["--fps", str(FPS), "--method", "none"]
    res = CliRunner().invoke(app, ["fuse", *base, "--out", str(tmp_path / "a"), "--world-up", "-y"])
    assert res.exit_code == 0, res.output
    js = json.loads((tmp_path / "a" / "capture.json").read_text())["diagnostics"]
    assert js["world_up"]["rig_up"] == [0.0, -1.0, 0.0] and js["world_up"]["subject_tilt_deg"] < 5
    assert 'world_up = "-y"' in (tmp_path / "a" / "fuse.toml").read_text()
    res = CliRunner().invoke(app, ["fuse", *base, "--out", str(tmp_path / "b")])
    assert res.exit_code == 0 and "warning: the subject stands along -y" in res.output
    res = CliRunner().invoke(app, ["fuse", *base, "--out", str(tmp_path / "c"), "--world-up", "q"])
    assert res.exit_code != 0 and "world_up must be 'auto', an axis" in res.output


def test_the_subjects_up_on_real_motion_clips(shared_data) -> None:
    from fusepose.data.retarget import load_bvh

    clips = sorted((shared_data / "mocap").glob("*/*.bvh"))
    if not clips:
        pytest.skip("no BVH clip in the real recordings")
    rest = SKEL.rest_pose(SKEL.default_bone_lengths(torch.float64))
    off = {}
    for path in clips:
        seq = load_bvh(path, dtype=torch.float64)  # z up by the reader's conventions
        up, _ = subject_up(seq.positions, rest, SKEL)
        off[path.name] = round(angle_deg(up, Z), 2)
    print(f"\nthe subject's up from the true z (deg): {off}")
    assert max(off.values()) < 12.0


def _imu_bone_error_deg(result, truth_out: torch.Tensor) -> float:
    """Median angle (deg) between the IMU bones' directions and the true bones (output world)."""
    from fusepose.rotations import quat_apply

    joints = list(result.imu_joints)
    parents = [SKEL.parents[j] for j in joints]
    rest = result.rest_pose[joints] - result.rest_pose[parents]
    imu = quat_apply(result.imu_rotations, rest.expand_as(truth_out[:, joints]))
    true = truth_out[:, joints] - truth_out[:, parents]
    cos = torch.nn.functional.cosine_similarity(imu, true, dim=-1).clamp(-1, 1)
    return math.degrees(float(torch.acos(cos).nanmedian()))


def test_a_tilted_rig_is_levelled_by_the_imus_vertical(capture, tmp_path) -> None:  # noqa: F811
    """A rig whose z is 4 deg off gravity (a board not level): warned about with the offsets
    found from the capture; ``world_up="auto"`` takes the IMUs' vertical (not the legs')."""
    root = capture["root"]
    tilt = roma.rotvec_to_rotmat(torch.tensor([math.radians(4.0), 0.0, 0.0], dtype=torch.float64))
    write_toml_rig(rotate_cameras(read_toml_rig(root / "rig.toml"), tilt), tmp_path / "rig.toml")
    truth = capture["truth"]
    with pytest.warns(UserWarning, match=r"the IMUs' vertical is 4\.\d deg from the world's z"):
        tilted = _run(capture, str(tmp_path / "rig.toml"), "auto")
    levelled = _run(capture, str(tmp_path / "rig.toml"), "auto", world_up="auto")
    d = levelled.diagnostics["world_up"]
    A = torch.tensor(d["rotation"], dtype=torch.float64)  # output = A rig = A tilt truth
    off = angle_deg(A.T @ Z, tilt @ Z)
    e_tilted = _imu_bone_error_deg(tilted, truth @ tilt.T)
    e_level = _imu_bone_error_deg(levelled, truth @ (A @ tilt).T)
    tilt_found = tilted.diagnostics["imu_vertical_tilt_deg"]
    print(
        f"\nrig 4 deg off gravity: the IMUs' vertical {tilt_found:.2f} deg from its z; "
        f"world_up=auto levels it to {off:.2f} deg; the self-calibrated IMU bones' median error "
        f"{e_tilted:.2f} deg tilted, {e_level:.2f} deg levelled"
    )
    assert abs(tilt_found - 4.0) < 0.3
    assert d["up_from"] == "imus" and off < 0.3
    assert levelled.diagnostics["imu_vertical_tilt_deg"] < 0.1
    assert e_level < 1.0 and e_tilted > e_level + 0.5
    assert not any("IMUs' vertical" in w for w in levelled.diagnostics.get("warnings", []))
